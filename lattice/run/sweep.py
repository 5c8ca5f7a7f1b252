"""Sweeps: one scene over seeds and parameter sets, one task each, on a
:class:`concurrent.futures.Executor` (a process pool by default, or Dask), resumable.

The scene interface
-------------------
A *scene* is a callable taking keyword arguments, ``seed`` among them, and returning an
object with ``summary()`` (or ``to_dict()``) or a dict: JSON-able, its numeric leaves the
scalars a sweep aggregates (:mod:`lattice.run.aggregate`), its ``success`` key (or attribute),
when present, whether the run converged. A name of :data:`lattice.scenes.REGISTRY` is that
NSIM scene as ``nsim scene run`` runs it (:func:`lattice.run.scene_tasks.scene_task`: keywords
``preset``, ``law``, ``domain`` and preset overrides); any other scene is named
``"package.module:function"`` (the bare builders: ``lattice.scenes.builders:pinned_sphere``),
its options read from its signature (:func:`scene_parameters`).

Result files
------------
Each finished task is written atomically (:func:`nsim_theory.atomic.write_atomic`) to
``OUT/<scene>_seed-<s>_<key>-<value>..._nsim-<version>_<hash>.json`` holding the task
(scene, seed, params, library version), the scene's summary and the task's wall time.
A rerun reuses every file whose stored task is the same and recomputes the rest (missing,
unreadable or written for another task or version; one that is there but unusable costs a
warning naming it). Non-finite floats are stored as null. Keywords given to every task as
``context`` (where a task reads and writes) are not part of the task and do not name its file.

Workers
-------
A process pool (``spawn``) whose workers are pinned to ``threads_per_worker`` BLAS/OpenMP
threads (threadpoolctl, plus the environment variables for libraries loaded later; default
``cpu_count // workers``), or a Dask ``Client.get_executor()`` on a ``LocalCluster`` or a
scheduler address (the optional ``dask`` extra). A worker process that dies (killed,
segfault) breaks a process pool: the tasks it held are rerun one at a time in a fresh
one-worker pool, so the task that kills its worker is reported failed and the others finish.
With ``first_alone``, the first task to run of each parameter set runs before the others, one
at a time, so that what the set's tasks share through a cache is computed by one task only.
"""

from __future__ import annotations

import concurrent.futures as cf
import functools
import hashlib
import importlib
import inspect
import json
import math
import os
import re
import time
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from nsim_theory import __version__
from nsim_theory.atomic import write_atomic
from nsim_theory.errors import NsimError

from .._lib.memory import keep_freed_memory
from .._lib.pool import pin_threads, process_pool
from .._lib.store import EntryError, read_json, warn_unusable
from ..scenes import REGISTRY, check_scene
from .aggregate import aggregate, scalars
from .scene_tasks import scene_task

__all__ = ["SweepError", "Task", "TaskReport", "SweepResult", "ParamSpec", "resolve_scene", "scene_parameters",
           "expand_tasks", "run_sweep", "aggregate", "scalars"]

#: scene arguments a sweep never sets (objects, not options; a scene's ``law=None`` takes a Law object
#: and has no type: not an option either; a ``law: str`` key such as :func:`lattice.bench.decay.decay_record`'s is)
_NOT_OPTIONS = {"seed", "callback", "network", "x0"}
_DIED = "the worker process died while running this task (killed or crashed)"
#: the largest task file read back (a scene's summary takes a few kB)
MAX_TASK_FILE_BYTES = 16 * 2 ** 20


class SweepError(NsimError, ValueError):
    """A sweep cannot run as asked (unknown scene or parameter, bad value, scheduler unavailable)."""


# ----------------------------------------------------------------------------- scenes
def resolve_scene(name: str) -> Callable[..., Any]:
    """The scene callable for ``name``: the NSIM scene of a :data:`lattice.scenes.REGISTRY` name
    (:func:`lattice.run.scene_tasks.scene_task` bound to it) or ``"module:function"``."""
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise SweepError(f"cannot load scene {name!r}: {exc}") from None
    if name not in REGISTRY:
        raise SweepError(f"unknown scene {name!r}; scenes: {', '.join(REGISTRY)}, or MODULE:FUNCTION "
                         "(e.g. lattice.scenes.builders:pinned_sphere)")
    return functools.partial(scene_task, name)


@dataclass(frozen=True)
class ParamSpec:
    """One settable scene option: its Python name, element type, default and length (tuples)."""

    name: str
    kind: type            # int, float, str or bool (the element type for a tuple)
    default: Any
    length: int | None = None   # number of elements for a tuple-valued option

    def parse(self, text: str) -> Any:
        """One value from text (``true``/``false`` for a bool)."""
        text = text.strip()
        try:
            if self.kind is bool:
                low = text.lower()
                if low not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError
                return low in ("true", "1", "yes")
            if self.kind is int:
                return int(text)
            if self.kind is float:
                return float(text)
            return text
        except ValueError:
            raise SweepError(f"{self.name} expects {self.kind.__name__}, got {text!r}") from None


def _element_type(hint, default) -> type | None:
    args = typing.get_args(hint)
    if args:        # X | None
        args = [a for a in args if a is not type(None)]
        hint = args[0] if len(args) == 1 else None
    if hint in (int, float, str, bool):
        return hint
    if default is not None and type(default) in (int, float, str, bool):
        return type(default)
    return None


def scene_parameters(scene: str | Callable[..., Any]) -> dict[str, ParamSpec]:
    """The options of a scene a sweep can set, read from its signature: keyword parameters
    with a number, string, bool or tuple-of-numbers default (or such an annotation)."""
    fn = resolve_scene(scene) if isinstance(scene, str) else scene
    sig = inspect.signature(fn)
    try:
        hints = typing.get_type_hints(fn)
    except Exception:       # unresolvable annotations: fall back on the defaults
        hints = {}
    out: dict[str, ParamSpec] = {}
    for name, p in sig.parameters.items():
        if name in _NOT_OPTIONS or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        default = None if p.default is p.empty else p.default
        if isinstance(default, (tuple, list)) and default and all(isinstance(v, (int, float)) for v in default):
            out[name] = ParamSpec(name, float, tuple(default), len(default))
            continue
        kind = _element_type(hints.get(name), default)
        if kind is not None:
            out[name] = ParamSpec(name, kind, default)
    return out


# ----------------------------------------------------------------------------- tasks
def _canonical(obj: Any) -> Any:
    """JSON-able, with tuples as lists and non-finite floats as None (strict JSON)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): _canonical(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if hasattr(obj, "item") and getattr(obj, "shape", None) == ():     # numpy scalar
        return _canonical(obj.item())
    if hasattr(obj, "tolist"):
        return _canonical(obj.tolist())
    return str(obj)


def _token(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, list):
        return "x".join(_token(u) for u in v)
    return str(v)


@dataclass(frozen=True, eq=False)
class Task:
    """One run of ``scene`` at ``seed`` with keyword ``params`` (stored JSON-canonical)."""

    scene: str
    seed: int
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "params", _canonical(dict(self.params)))

    def spec(self, version: str = __version__) -> dict:
        """What a result file must hold to be reused for this task."""
        return {"scene": self.scene, "seed": self.seed, "params": self.params, "nsim_version": version}

    def filename(self, version: str = __version__) -> str:
        """``<scene>_seed-<s>_<k>-<v>..._nsim-<version>_<hash>.json``; the hash of the full
        task keeps names distinct where characters had to be replaced."""
        parts = [self.scene, f"seed-{self.seed}"] + [f"{k}-{_token(v)}" for k, v in sorted(self.params.items())]
        stem = re.sub(r"[^A-Za-z0-9.+=-]+", "_", "_".join(parts + [f"nsim-{version}"]))[:180]
        digest = hashlib.sha1(json.dumps(self.spec(version), sort_keys=True).encode()).hexdigest()[:8]
        return f"{stem}_{digest}.json"


def expand_tasks(scene: str, seeds: Iterable[int], params: Mapping[str, Any] | None = None,
                 grid: Mapping[str, Sequence[Any]] | None = None) -> list[Task]:
    """One task per (parameter set, seed): ``params`` fixed, every combination of ``grid``'s values."""
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise SweepError("give at least one seed")
    if len(set(seeds)) != len(seeds):
        raise SweepError(f"seeds repeat: {seeds}")
    params = dict(params or {})
    grid = {k: list(v) for k, v in (grid or {}).items()}
    for k, values in grid.items():
        if k in params:
            raise SweepError(f"{k} is both fixed and varied; give it once")
        if not values:
            raise SweepError(f"{k} needs at least one value")
    sets: list[dict] = [dict(params)]
    for k, values in grid.items():
        sets = [{**s, k: v} for s in sets for v in values]
    try:        # one spelling per value: radius=5 and radius=5.0 are the same task (and file)
        floats = {k for k, spec in scene_parameters(scene).items() if spec.kind is float and spec.length is None}
    except SweepError:
        floats = set()
    sets = [{k: float(v) if k in floats and isinstance(v, int) and not isinstance(v, bool) else v
             for k, v in s.items()} for s in sets]
    return [Task(scene, seed, p) for p in sets for seed in seeds]


# ----------------------------------------------------------------------------- reports
@dataclass(frozen=True)
class TaskReport:
    """What became of one task: ``status`` is "computed", "reused" or "failed"."""

    seed: int
    params: dict
    status: str
    file: str | None
    wall_s: float | None            # the task's own compute time (for a reused task, as recorded)
    message: str | None = None      # why it failed
    success: bool | None = None     # the scene's own convergence flag, where it reports one
    result: dict | None = field(default=None, repr=False)

    def summary(self) -> dict:
        out = {"seed": self.seed, "params": self.params, "status": self.status, "file": self.file,
               "wall_s": self.wall_s, "success": self.success}
        if self.message is not None:
            out["message"] = self.message
        return out


@dataclass(frozen=True)
class SweepResult:
    """All tasks of a sweep and the aggregate of each parameter set over its seeds."""

    scene: str
    out: Path
    version: str
    scheduler: str
    workers: int | None
    threads_per_worker: int | None
    tasks: tuple
    aggregate: tuple
    wall_s: float

    @property
    def counts(self) -> dict[str, int]:
        return {s: sum(t.status == s for t in self.tasks) for s in ("computed", "reused", "failed")}

    @property
    def success(self) -> bool:
        """No task failed (a scene that ran but did not converge is not a failed task)."""
        return self.counts["failed"] == 0

    def summary(self) -> dict:
        return {"scene": self.scene, "out": str(self.out), "nsim_version": self.version,
                "scheduler": self.scheduler, "workers": self.workers,
                "threads_per_worker": self.threads_per_worker, "wall_s": round(self.wall_s, 3),
                "counts": self.counts, "tasks": [t.summary() for t in self.tasks],
                "aggregate": list(self.aggregate)}


# ----------------------------------------------------------------------------- workers
def _summary_of(result: Any) -> tuple[dict, bool | None]:
    for name in ("summary", "to_dict"):
        fn = getattr(result, name, None)
        if callable(fn):
            summary = fn()
            break
    else:
        if not isinstance(result, Mapping):
            raise TypeError(f"a scene must return an object with summary() or to_dict(), got {type(result).__name__}")
        summary = result
    summary = _canonical(summary)
    success = summary.get("success", getattr(result, "success", None))
    return summary, (None if success is None else bool(success))


def _execute(scene: str, seed: int, params: dict, threads: int | None, marker: str | None,
             keep_freed: bool = False, context: dict | None = None) -> dict:
    """Run one task (in a worker): mark it started, pin threads, set the malloc policy, call the
    scene with the task's ``params`` and the sweep's ``context``."""
    if marker:
        Path(marker).write_text(str(os.getpid()))
    if threads:
        pin_threads(threads)
    if keep_freed:
        keep_freed_memory()
    fn = resolve_scene(scene)
    t0 = time.perf_counter()
    result = fn(seed=seed, **params, **(context or {}))
    wall = time.perf_counter() - t0
    summary, success = _summary_of(result)
    return {"result": summary, "success": success, "wall_s": round(wall, 4)}


class _Dask:
    """A Dask executor on a fresh LocalCluster (``"dask"``) or a running scheduler (an address)."""

    def __init__(self, scheduler: str, workers: int) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise SweepError("the Dask scheduler needs the optional dask extra: pip install 'nsim[dask]'") from None
        import logging
        self.cluster = None
        if scheduler == "dask":
            import dask
            # workers that are not daemons may start processes of their own (an NSIM task's reference pool)
            with dask.config.set({"distributed.worker.daemon": False}):
                self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                            dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise SweepError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        self.executor = self.client.get_executor(pure=False)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


# ----------------------------------------------------------------------------- the sweep
def _task_file_problem(doc: Any, spec: dict) -> str | None:
    """Why ``doc`` is not a finished run of the task ``spec`` (None: it is one)."""
    if not isinstance(doc, dict):
        return f"a JSON {type(doc).__name__}, not an object"
    wall = doc.get("wall_s")
    for bad, why in ((doc.get("task") != spec, "written for another task or version" if "task" in doc else "no task"),
                     (not isinstance(doc.get("result"), dict), "no result object"),
                     (doc.get("success") not in (True, False, None), "success is not true, false or null"),
                     (isinstance(wall, bool) or not isinstance(wall, (int, float, type(None))), "wall_s not a number")):
        if bad:
            return why
    return None


def _load(path: Path, task: Task, version: str) -> dict | None:
    """The stored record if ``path`` holds a finished run of exactly ``task``, else None (warned if unusable)."""
    if not path.exists():
        return None
    try:
        doc = read_json(path, MAX_TASK_FILE_BYTES)
        problem = _task_file_problem(doc, task.spec(version))
    except EntryError as exc:
        problem = str(exc)
    if problem is not None:
        warn_unusable(path, problem, "sweep task file", "running the task again")
        return None
    return doc


class _Runner:
    """The bookkeeping of one sweep: which tasks are done, their files and markers, the reports."""

    def __init__(self, scene: str, tasks: list[Task], out: Path, version: str, threads: int | None,
                 markers: bool, callback, keep_freed: bool = False, context: dict | None = None) -> None:
        self.scene, self.tasks, self.out, self.version = scene, tasks, out, version
        self.keep_freed, self.context = keep_freed, context
        self.names = [t.filename(version) for t in tasks]
        self.threads, self.markers, self.callback = threads, markers, callback
        self.reports: dict[int, TaskReport] = {}

    def record(self, i: int, report: TaskReport) -> None:
        self.reports[i] = report
        if self.callback is not None:
            self.callback(report, len(self.reports), len(self.tasks))

    def fail(self, i: int, message: str) -> None:
        t = self.tasks[i]
        self.record(i, TaskReport(t.seed, t.params, "failed", None, None, message=message))

    def marker(self, i: int) -> Path:
        return self.out / f".{self.names[i]}.running"

    def reuse(self) -> list[int]:
        """Record the tasks whose file is already there; return the others."""
        todo = []
        for i, t in enumerate(self.tasks):
            path = self.out / self.names[i]
            doc = _load(path, t, self.version)
            if doc is None:
                todo.append(i)
                self.marker(i).unlink(missing_ok=True)
                for stale in self.out.glob(f".{self.names[i]}.*.tmp"):     # a write cut off by a kill
                    stale.unlink(missing_ok=True)
            else:
                self.record(i, TaskReport(t.seed, t.params, "reused", str(path), doc.get("wall_s"),
                                          success=doc.get("success"), result=doc["result"]))
        return todo

    def finish(self, i: int, fut: cf.Future) -> bool:
        """Record a finished future (written atomically if it ran); False if the executor broke under it."""
        t = self.tasks[i]
        try:
            value = fut.result()
        except cf.BrokenExecutor:
            return False        # its marker tells whether it had started
        except Exception as exc:   # the task's own failure: report it, go on
            self.marker(i).unlink(missing_ok=True)
            self.fail(i, f"{type(exc).__name__}: {exc}")
            return True
        self.marker(i).unlink(missing_ok=True)
        doc = {"task": t.spec(self.version), "result": value["result"], "success": value["success"],
               "wall_s": value["wall_s"]}
        path = self.out / self.names[i]
        write_atomic(path, json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + "\n")
        self.record(i, TaskReport(t.seed, t.params, "computed", str(path), value["wall_s"],
                                  success=value["success"], result=value["result"]))
        return True

    def batch(self, ex: cf.Executor, indices: list[int]) -> list[int]:
        """Submit ``indices``; record what finishes; return those lost to a broken executor."""
        futures: dict[cf.Future, int] = {}
        lost = []
        try:
            for i in indices:
                t = self.tasks[i]
                marker = str(self.marker(i)) if self.markers else None
                try:
                    futures[ex.submit(_execute, self.scene, t.seed, t.params, self.threads, marker,
                                      self.keep_freed, self.context)] = i
                except cf.BrokenExecutor:
                    lost.append(i)
            for fut in cf.as_completed(futures):
                if not self.finish(futures[fut], fut):
                    lost.append(futures[fut])
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
        return lost

    def on_processes(self, todo: list[int], workers: int) -> None:
        """Process pools: when a worker dies, the tasks that had started rerun one at a time
        in a fresh one-worker pool (the one that kills it again fails); the rest resubmit."""
        pending, rounds = todo, 0
        while pending:
            rounds += 1
            lost = self._in_pool(min(workers, len(pending)), pending)
            started = [i for i in lost if self.marker(i).exists()]
            for i in lost:
                self.marker(i).unlink(missing_ok=True)
            for i in started:
                if self._in_pool(1, [i]):
                    self.marker(i).unlink(missing_ok=True)
                    self.fail(i, _DIED)
            pending = [i for i in lost if i not in started]
            if pending and rounds > len(self.tasks):
                for i in pending:
                    self.fail(i, "the process pool kept breaking")
                return

    def _in_pool(self, workers: int, indices: list[int]) -> list[int]:
        pool = process_pool(workers, self.threads)
        try:
            return self.batch(pool, indices)
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def on_executor(self, ex: cf.Executor, todo: list[int], message: str) -> None:
        for i in self.batch(ex, todo):
            self.fail(i, message)


def _first_of_each_set(tasks: list[Task], todo: list[int]) -> list[int]:
    """The first index of ``todo`` of each parameter set, in order."""
    first: dict[str, int] = {}
    for i in todo:
        first.setdefault(json.dumps(tasks[i].params, sort_keys=True), i)
    return list(first.values())


def run_sweep(scene: str, tasks: Sequence[Task] | None = None, *, out: str | os.PathLike,
              seeds: Iterable[int] | None = None, params: Mapping[str, Any] | None = None,
              grid: Mapping[str, Sequence[Any]] | None = None, workers: int | None = None,
              scheduler: str = "processes", executor: cf.Executor | None = None,
              threads_per_worker: int | None = None,
              callback: Callable[[TaskReport, int, int], None] | None = None,
              version: str = __version__, keep_freed_memory: bool = False,
              context: Mapping[str, Any] | None = None, first_alone: bool = False) -> SweepResult:
    """Run every task of a sweep (given, or :func:`expand_tasks` of ``seeds``, ``params``,
    ``grid``) and write each result to ``out``; finished tasks found there are reused.

    ``scheduler``: ``"processes"`` (a spawn process pool of ``workers``, default the CPU
    count), ``"dask"`` (a Dask LocalCluster of ``workers`` single-threaded workers) or a
    Dask scheduler address; or pass any ``executor`` (used as is, not shut down).
    ``callback(report, done, total)`` is called in this process as each task ends.
    A task that raises is reported failed with its message; the others go on.
    ``keep_freed_memory``: each worker calls :func:`lattice._lib.memory.keep_freed_memory` before
    its task (process-wide: not for an executor that runs tasks in this process).
    ``context``: keywords given to every task besides its own (picklable; not part of the task,
    so not of its file name). ``first_alone``: the first task to run of each parameter set runs
    before the others, one at a time (a cache the set's tasks share is then filled once).
    """
    t_start = time.perf_counter()
    if tasks is None:
        if seeds is None:
            raise SweepError("give tasks or seeds")
        tasks = expand_tasks(scene, seeds, params, grid)
    tasks = list(tasks)
    if len({t.filename(version) for t in tasks}) != len(tasks):
        raise SweepError("two tasks of the sweep are the same (same seed and parameters)")
    for t in tasks:
        if t.scene != scene:
            raise SweepError(f"task of scene {t.scene!r} in a sweep of {scene!r}")
    fn = resolve_scene(scene)   # fail early on an unknown scene ...
    for t in tasks:             # ... and on a geometry that cannot work (the scene's own checks)
        check_scene(fn, t.params)
        if set(context or {}) & set(t.params):
            raise SweepError(f"{', '.join(sorted(set(context) & set(t.params)))}: both a task parameter and context")
    if workers is not None and workers < 1:
        raise SweepError(f"workers must be >= 1, got {workers}")
    if threads_per_worker is not None and threads_per_worker < 1:
        raise SweepError(f"threads_per_worker must be >= 1, got {threads_per_worker}")
    local = executor is None and scheduler in ("processes", "dask")
    if executor is None and not local and workers is not None:
        raise SweepError("workers sizes a local pool; a Dask scheduler address brings its own workers")
    cores = os.cpu_count() or 1
    n_workers = (workers or cores) if local else workers
    # a caller's executor (threads, say) is pinned only when asked: it may run in this process
    threads = threads_per_worker or (None if executor is not None else max(1, cores // n_workers) if n_workers else 1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    run = _Runner(scene, tasks, out, version, threads, executor is None and scheduler == "processes", callback,
                  keep_freed_memory, None if context is None else dict(context))
    todo = run.reuse()
    # the first task of each set, alone: two workers that start tasks of one set together would both
    # compute the cache entries the set shares (an NSIM scene's reference curve and macro box)
    alone = _first_of_each_set(tasks, todo) if first_alone else []
    parts = [[i] for i in alone] + [[i for i in todo if i not in alone]]
    if executor is not None:
        label = type(executor).__name__
        for part in parts:
            run.on_executor(executor, part, "the executor broke: " + _DIED)
    elif scheduler == "processes":
        label = "processes"
        run.on_processes(alone, 1)          # one worker: one task at a time
        run.on_processes(parts[-1], n_workers)
    else:
        label = "dask" if scheduler == "dask" else f"dask {scheduler}"
        if todo:
            dask = _Dask(scheduler, n_workers or 1)
            try:
                for part in parts:
                    run.on_executor(dask.executor, part, _DIED)
            finally:
                dask.close()
    ordered = tuple(run.reports[i] for i in range(len(tasks)))
    return SweepResult(scene, out, version, label, n_workers, threads, ordered, tuple(aggregate(ordered)),
                       time.perf_counter() - t_start)
