"""The 3D verdicts from stored records (:func:`verdicts_from_records`) or from runs made now
(:func:`run_records`, then the same judging), preset by preset.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Callable, Iterable, Sequence

from nsim_theory.errors import DataError, DomainError

from ..network import check_seed
from ..scenes import PRESETS, read_records, run_scene, write_record
from .core import REGISTRY, SceneVerdict
from .rereference import REREFERENCED_SCENES, judge_with_reference, read_reference_record

__all__ = ["PRESET_ORDER", "scenes_needed", "load_records", "presets_in", "judge", "verdicts_from_records",
           "verdicts_with_reference", "run_records"]

#: the presets a verdict table shows, in this order
PRESET_ORDER = ("paper", "default", "quick")


def scenes_needed(ids: Iterable[str] | None = None) -> list[str]:
    """The scenes the claims ``ids`` (default all) are judged on, in the registry's order."""
    chosen = _chosen(ids)
    return list(dict.fromkeys(s for cid in chosen for s in REGISTRY[cid].scenes))


def _chosen(ids: Iterable[str] | None) -> list[str]:
    chosen = list(REGISTRY) if ids is None else list(ids)
    unknown = [i for i in chosen if i not in REGISTRY]
    if unknown:
        raise DomainError(f"unknown 3D claim id(s) {', '.join(unknown)}; known: {', '.join(REGISTRY)}")
    return chosen


def presets_in(folder: str | Path) -> list[str]:
    """The presets that have records under ``folder``, in :data:`PRESET_ORDER`."""
    folder = Path(folder)
    found = {p.name for scene in PRESETS for p in (folder / scene).glob("*") if p.is_dir()}
    return [p for p in PRESET_ORDER if p in found]


def load_records(folder: str | Path, preset: str, scenes: Sequence[str]) -> dict:
    """scene -> its records at ``preset`` under ``folder`` (a scene without records is left out)."""
    if not Path(folder).is_dir():
        raise DataError(f"--records {folder}: not a folder")
    out = {s: read_records(folder, s, preset) for s in scenes}
    return {s: recs for s, recs in out.items() if recs}


def judge(records: dict, preset: str, ids: Iterable[str] | None = None,
          progress: Callable[[SceneVerdict], None] | None = None) -> list[SceneVerdict]:
    """Every chosen claim judged on ``records`` (scene -> records of one preset)."""
    out = []
    for cid in _chosen(ids):
        v = REGISTRY[cid].judge(records, preset)
        out.append(v)
        if progress:
            progress(v)
    return out


def verdicts_from_records(folder: str | Path, presets: Sequence[str] | None = None,
                          ids: Iterable[str] | None = None) -> list[SceneVerdict]:
    """The verdicts of every preset with records under ``folder`` (or of ``presets``)."""
    chosen = _chosen(ids)
    presets = presets_in(folder) if presets is None else list(presets)
    if not presets:
        raise DataError(f"--records {folder}: no scene records there (expected SCENE/PRESET/seed-S.json)")
    scenes = scenes_needed(chosen)
    return [v for preset in presets for v in judge(load_records(folder, preset, scenes), preset, chosen)]


def verdicts_with_reference(folder: str | Path, reference: str | Path, presets: Sequence[str] | None = None,
                            ids: Iterable[str] | None = None) -> list[SceneVerdict]:
    """The verdicts of the cell scenes' claims under ``folder`` with NSIM recomputed against the
    reference-curve record ``reference`` (a JSON file of a record), preset by preset
    (:func:`lattice.verdicts.rereference.judge_with_reference`)."""
    chosen = _chosen(ids)
    ref = read_reference_record(reference)
    presets = presets_in(folder) if presets is None else list(presets)
    scenes = [*REREFERENCED_SCENES, "macro-calibration"]
    return [v for preset in presets for v in judge_with_reference(load_records(folder, preset, scenes), preset, ref,
                                                                  chosen)]


def run_records(preset: str, seeds: Sequence[int], out: str | Path, *, cache_dir: str | Path | None = None,
                ids: Iterable[str] | None = None, workers: int = 1, command: str = "",
                progress: Callable[[str, int], None] | None = None) -> Path:
    """Run every scene the claims need at ``preset`` for each seed and store the records under
    ``out``; the seed-independent scenes (the reference curve: fixed realisation seeds) run once.
    The reference curves and macro boxes are shared through ``cache_dir`` (default: a temporary
    folder that goes with the call)."""
    if preset not in PRESET_ORDER:
        raise DomainError(f"unknown preset {preset!r}; presets: {', '.join(PRESET_ORDER)}")
    for s in seeds:
        check_seed(s, DomainError)
    scenes = scenes_needed(ids)
    with tempfile.TemporaryDirectory(prefix="nsim-verdict-cache-") as tmp:
        cache = Path(cache_dir) if cache_dir is not None else Path(tmp)
        for scene in scenes:
            for seed in (seeds[:1] if scene == "reference-curve" else seeds):
                if progress:
                    progress(scene, seed)
                run = run_scene(scene, preset, seed=int(seed), cache_dir=cache, workers=workers)
                write_record(run, out, command)
    return Path(out)
