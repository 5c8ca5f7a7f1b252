"""The NSIM scenes over seeds: :func:`run_scene_sweep` runs one scene of
:data:`lattice.scenes.REGISTRY` at a preset, as ``nsim scene run`` does, once per seed and
parameter set, on :func:`lattice.run.run_sweep`'s pool or Dask (resumable, failures isolated).

Every task of a sweep in ``OUT`` writes its result file to ``OUT`` (:mod:`lattice.run.sweep`)
and its record (:func:`lattice.scenes.write_record`) to ``OUT/records``
(:func:`lattice.run.scene_tasks.record_folder`: ``OUT/records/<scene>/<preset>/seed-<s>.json``
and ``.npz`` for the preset as it is). All tasks read and write one cache (default
``OUT/cache``), so the reference curve and the macro box, which do not depend on the scene's
seed, are computed once per parameter set.
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import os
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from nsim_theory import __version__

from .._lib.store import warn_unusable
from ..network import check_seed
from ..scenes import PRESETS, REGISTRY, preset_params, validate_params
from .scene_tasks import CONTEXT_KEYS, TASK_KEYS, task_record_paths
from .sweep import SweepError, SweepResult, Task, TaskReport, expand_tasks, run_sweep

__all__ = ["run_scene_sweep", "scene_tasks_of", "canonical_overrides"]

#: names an override cannot take (they are the task's own keywords)
_RESERVED = {"scene", "seed", *TASK_KEYS, *CONTEXT_KEYS}


def canonical_overrides(scene: str, preset: str, overrides: Mapping[str, Any] | None) -> dict:
    """``overrides`` with each preset key's value in the preset's type (``probes=30.0`` -> 30,
    tuples as lists), law parameters as given: one spelling, so one task file, per value."""
    overrides = dict(overrides or {})
    bad = sorted(set(overrides) & _RESERVED)
    if bad:
        raise SweepError(f"{', '.join(bad)}: not a preset key or law parameter (a keyword of the sweep's task)")
    p, law_params = preset_params(scene, preset, overrides)
    out = {}
    for k in overrides:
        v = p[k] if k in PRESETS[scene][preset] else law_params[k]
        out[k] = list(v) if isinstance(v, tuple) else v
    return out


def scene_tasks_of(scene: str, preset: str, seeds: Iterable[int], *, law: str | None = None,
                   domain: Sequence[float] | None = None, params: Mapping[str, Any] | None = None,
                   grid: Mapping[str, Sequence[Any]] | None = None) -> list[Task]:
    """The tasks of an NSIM sweep, one per (parameter set, seed): ``params`` (preset keys, law
    parameters) fixed, every combination of ``grid``'s values; each set refused before any work
    when the scene cannot run it (:func:`lattice.scenes.validate_params`), each seed when invalid."""
    if scene not in REGISTRY:
        raise SweepError(f"unknown scene {scene!r}; scenes: {', '.join(REGISTRY)}")
    seeds = [int(s) for s in seeds]
    for s in seeds:
        check_seed(s, SweepError)
    fixed = canonical_overrides(scene, preset, params)
    varied = {k: [canonical_overrides(scene, preset, {k: v})[k] for v in values] for k, values in (grid or {}).items()}
    for combo in itertools.product(*varied.values()):
        p, _ = preset_params(scene, preset, {**fixed, **dict(zip(varied, combo))})
        validate_params(p)
    task = {"preset": preset, **({} if law is None else {"law": law}),
            **({} if domain is None else {"domain": [float(domain[0]), float(domain[1])]}), **fixed}
    return expand_tasks(scene, seeds, task, varied)


def _forget_tasks_without_records(tasks: list[Task], out: Path, version: str) -> None:
    """A task file whose record is missing is not a finished task: warn and remove it, so the
    sweep runs the task again and writes both."""
    for t in tasks:
        path = out / t.filename(version)
        missing = [str(p) for p in task_record_paths(out / "records", t.scene, t.seed, t.params) if not p.exists()]
        if path.exists() and missing:
            warn_unusable(path, f"its record {missing[0]} is missing", "sweep task file", "running the task again")
            path.unlink()


def run_scene_sweep(scene: str, preset: str = "default", *, seeds: Iterable[int], out: str | os.PathLike,
                    law: str | None = None, domain: Sequence[float] | None = None,
                    params: Mapping[str, Any] | None = None, grid: Mapping[str, Sequence[Any]] | None = None,
                    cache_dir: str | os.PathLike | None = None, use_cache: bool = True, workers: int = 1,
                    jobs: int | None = 1, scheduler: str = "processes", executor: cf.Executor | None = None,
                    threads_per_worker: int | None = None,
                    callback: Callable[[TaskReport, int, int], None] | None = None, command: str | None = None,
                    keep_freed_memory: bool = False, version: str = __version__) -> SweepResult:
    """Run NSIM scene ``scene`` at ``preset`` for every seed and parameter set
    (:func:`scene_tasks_of`), each task as :func:`lattice.scenes.run_scene` with ``law``,
    ``domain``, the overrides and ``workers`` reference processes; results in ``out``, records in
    ``out/records`` (their command: ``command``, else each task's ``nsim scene run`` line).

    The cache is ``cache_dir`` (default ``out/cache``; none with ``use_cache=False``), one for
    all tasks. ``jobs`` tasks run at once on ``scheduler`` (or ``executor``), as
    :func:`lattice.run.run_sweep`'s ``workers``. A rerun reuses each finished task whose record is
    there too. The aggregate is over the seeds of each parameter set.
    """
    if not (isinstance(workers, int) and workers >= 1):
        raise SweepError(f"workers (the reference's processes per task) must be an integer >= 1, got {workers!r}")
    tasks = scene_tasks_of(scene, preset, seeds, law=law, domain=domain, params=params, grid=grid)
    out = Path(out)
    cache = None if not use_cache else Path(cache_dir) if cache_dir is not None else out / "cache"
    context = {"cache_dir": None if cache is None else str(cache), "record_dir": str(out / "records"),
               "command": command, "workers": workers}
    out.mkdir(parents=True, exist_ok=True)
    _forget_tasks_without_records(tasks, out, version)
    # first_alone: the first task of each parameter set fills the cache (reference curve, macro box)
    # before the set's other tasks start, so no two workers compute the same entry at once
    return run_sweep(scene, tasks, out=out, workers=jobs, scheduler=scheduler, executor=executor,
                     threads_per_worker=threads_per_worker, callback=callback, version=version,
                     keep_freed_memory=keep_freed_memory, context=context, first_alone=True)
