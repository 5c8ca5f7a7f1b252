"""What ``nsim verify --scenes`` and ``nsim docs`` reach through the ``nsim.scene_verdicts`` entry
point, so that nsim_theory never imports lattice: :data:`PROVIDER`."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Callable, Iterable, Sequence

from .core import REGISTRY, SceneVerdict
from .evaluate import run_records, verdicts_from_records, verdicts_with_reference
from .figures import write_figures
from .pages import RECORDS_FOLDER, result_pages

__all__ = ["SceneVerdicts", "PROVIDER"]


class SceneVerdicts:
    """The 3D claims: their ids, verdicts from stored records or from runs made now, and pages."""

    @property
    def ids(self) -> list[str]:
        return list(REGISTRY)

    def verify(self, *, records: str | Path | None = None, preset: str | None = None,
               seeds: Sequence[int] = (0, 1), ids: Iterable[str] | None = None, workers: int = 1,
               command: str = "", write_records: str | Path | None = None,
               progress: Callable[[str], None] | None = None,
               reference: str | Path | None = None) -> list[SceneVerdict]:
        """Verdicts from the records under ``records`` (every preset there, or ``preset``), or,
        without ``records``, from runs of ``preset`` (default ``quick``) over ``seeds`` made now,
        their records kept in ``write_records`` when given. ``reference`` (a reference-curve
        record's JSON file): the cell scenes' claims are judged again with NSIM against it, and
        those verdicts follow the scenes' own."""
        if records is not None:
            presets = None if preset is None else [preset]
            own = verdicts_from_records(records, presets, ids)
            if reference is None:
                return own
            return own + verdicts_with_reference(records, reference, presets, ids)
        preset = preset or "quick"
        with tempfile.TemporaryDirectory(prefix="nsim-verdict-records-") as tmp:
            out = Path(write_records) if write_records is not None else Path(tmp)
            run_records(preset, list(seeds), out, ids=ids, workers=workers, command=command,
                        progress=(lambda scene, seed: progress(f"{scene} seed {seed}")) if progress else None)
            return verdicts_from_records(out, [preset], ids)

    def pages(self, docs: str | Path) -> dict[str, str]:
        """The generated pages of the 3D verdicts, from the records under ``docs/records``."""
        folder = Path(docs) / RECORDS_FOLDER
        return result_pages(folder) if folder.is_dir() else {}

    def figures(self, docs: str | Path) -> list[Path]:
        """Draw the pages' figures from the records under ``docs/records`` into ``docs``."""
        folder = Path(docs) / RECORDS_FOLDER
        return write_figures(folder, docs) if folder.is_dir() else []


PROVIDER = SceneVerdicts()
