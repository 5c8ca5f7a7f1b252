"""The task of an NSIM scene sweep: one :func:`lattice.scenes.run_scene` at a seed, its record
written, its summary returned.

:func:`scene_task` is what a sweep runs for a scene of :data:`lattice.scenes.REGISTRY`
(:func:`lattice.run.sweep.resolve_scene`); it lives at module level, so spawned workers import it.
Its keywords are of two kinds: the task itself (``preset``, ``law``, ``domain`` and the overrides
of preset keys or law parameters, :data:`TASK_KEYS` and the rest), which name its result file,
and where it reads and writes (:data:`CONTEXT_KEYS`: the cache, the record folder, the command
stored in the record, the reference's processes), which a sweep passes beside them.
"""

from __future__ import annotations

import hashlib
import json
import re
import shlex
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..scenes import record_paths, run_scene, write_record

__all__ = ["TASK_KEYS", "CONTEXT_KEYS", "scene_task", "record_folder", "task_record_paths", "scene_run_command"]

#: the keywords of :func:`scene_task` that are part of the task and not an override
TASK_KEYS = ("preset", "law", "domain")
#: the keywords of :func:`scene_task` that say where it reads and writes, not what it computes
CONTEXT_KEYS = ("cache_dir", "record_dir", "command", "workers")


def _text(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, (list, tuple)):
        return ",".join(_text(u) for u in v)
    return str(v)


def record_folder(root: str | Path, law: str | None = None, domain: Sequence[float] | None = None,
                  overrides: Mapping[str, Any] | None = None) -> Path:
    """Where a task's record goes: ``root`` for the preset as it is; ``root/<label>`` for a task
    with a law, a domain or overrides, ``<label>`` their ``key-value`` pairs joined by ``_`` in
    key order (``probes-20``, ``law-linear_radius-10.0``), with a hash of them appended when
    characters had to be replaced to make a folder name."""
    changes = {k: v for k, v in {"law": law, "domain": domain, **dict(overrides or {})}.items() if v is not None}
    if not changes:
        return Path(root)
    raw = "_".join(f"{k}-{_text(v)}" for k, v in sorted(changes.items()))
    label = re.sub(r"[^A-Za-z0-9.,+=-]+", "_", raw)[:120]
    if label != raw:
        digest = hashlib.sha1(json.dumps(changes, sort_keys=True, default=str).encode()).hexdigest()[:8]
        label = f"{label}_{digest}"
    return Path(root) / label


def task_record_paths(record_dir: str | Path, scene: str, seed: int, params: Mapping[str, Any]) -> tuple[Path, Path]:
    """The (summary, arrays) record files of the task of ``scene`` at ``seed`` whose keywords are
    ``params`` (a :class:`lattice.run.Task`'s: ``preset``, ``law``, ``domain``, overrides)."""
    overrides = {k: v for k, v in params.items() if k not in TASK_KEYS}
    folder = record_folder(record_dir, params.get("law"), params.get("domain"), overrides)
    return record_paths(folder, scene, params.get("preset", "default"), seed)


def scene_run_command(scene: str, preset: str, seed: int, law: str | None = None,
                      domain: Sequence[float] | None = None, overrides: Mapping[str, Any] | None = None) -> str:
    """The ``nsim scene run`` command line that runs the same scene, preset, seed and overrides."""
    words = ["nsim", "scene", "run", scene, "--preset", preset, "--seed", str(int(seed))]
    if law is not None:
        words += ["--law", law]
    if domain is not None:
        words += [f"--domain={float(domain[0])!r},{float(domain[1])!r}"]
    for k, v in sorted((overrides or {}).items()):
        value = ",".join(str(float(u)) for u in v) if isinstance(v, (list, tuple)) else \
            str(int(v)) if isinstance(v, bool) else str(v)
        words += ["--param", f"{k}={value}"]
    return shlex.join(words)


def scene_task(scene: str, seed: int, *, preset: str = "default", law: str | None = None,
               domain: Sequence[float] | None = None, cache_dir: str | None = None, record_dir: str | None = None,
               command: str | None = None, workers: int = 1, **overrides: Any) -> dict:
    """Run ``scene`` at ``preset`` and ``seed`` as ``nsim scene run`` does (``overrides``: preset
    keys and law parameters; ``workers``: the reference's processes); store its record under
    ``record_dir`` (:func:`record_folder`; the record's command is ``command``, else
    :func:`scene_run_command`) when given; return :meth:`lattice.scenes.SceneRun.to_dict`, with the
    record's summary file under ``record``."""
    run = run_scene(scene, preset, law=law, params=overrides, seed=seed, cache_dir=cache_dir,
                    domain=None if domain is None else (float(domain[0]), float(domain[1])), workers=workers)
    out = run.to_dict()
    if record_dir is not None:
        folder = record_folder(record_dir, law, domain, overrides)
        js, _ = write_record(run, folder, command or scene_run_command(scene, preset, seed, law, domain, overrides))
        out["record"] = str(js)
    return out
