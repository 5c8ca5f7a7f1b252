"""``nsim scene ...``: the lattice package's face (it prints; the library does not).

The benchmarks are suites of ``nsim bench`` (:mod:`lattice.bench`)."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

from nsim_theory.atomic import write_atomic
from nsim_theory.cli import DOMAIN_HELP, NEGATIVE_NUMBER, command_line, domain_from_args, dump_json
from nsim_theory.errors import NsimError

from .._lib.memory import keep_freed_memory, peak_memory_mb
from .._lib.progress import log
from ..scenes import PRESETS, REGISTRY, run_scene, write_figures, write_record
from .caches import default_scene_cache
from .scene_sweep import run_scene_sweep, scene_tasks_of
from .sweep import ParamSpec, expand_tasks, run_sweep, scene_parameters
from .vtk import write_scene_vtk

__all__ = ["register_scene", "add_scene_options", "preset_options"]


def _positive(kind):
    def conv(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        return value
    return conv


# ----------------------------------------------------------------------------- scene sweep
def _register_sweep(sub) -> None:
    sw = sub.add_parser(
        "sweep", help="run a scene over seeds and parameter sets (process pool or Dask), resumable, aggregated",
        usage="nsim scene sweep NAME [--preset P] [scene options] [--param K=V ...] [--law L] [--workers N] "
              "--seeds S [S ...] [--set KEY=V1,V2 ...] [--jobs N] [--scheduler processes|dask|ADDRESS] --out DIR "
              "[--json] ...",
        description="NAME is a scene of `nsim scene list`, run as `nsim scene run NAME` runs it and with its flags "
                    "(--preset, --law, --domain, --param, the preset's keys, --cache/--no-cache, --workers), once "
                    "per seed and --set combination, --jobs tasks at a time. Each task's result file goes to DIR "
                    "(named by its parameters and the library version; a rerun reuses finished tasks and "
                    "recomputes the rest), its record to DIR/records (NAME/PRESET/seed-S.json and .npz; a task "
                    "with overrides under DIR/records/<overrides>/); all tasks share one cache (default DIR/cache). "
                    "The aggregate is the mean, spread and 95 % interval over seeds of every scalar. NAME can "
                    "also be MODULE:FUNCTION, a function taking seed= and returning a dict or an object with "
                    "summary(), with the options of its signature: the bare scene builders are "
                    "lattice.scenes.builders:pinned_sphere, :ellipsoid_cell and :homogeneous_prestrain, another "
                    "example lattice.bench.decay:decay_record. `nsim scene sweep NAME --help` lists its options.")
    sw.add_argument("scene", nargs="?", metavar="NAME")
    sw.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    sw.set_defaults(handler=_scene_sweep)


class _OneLineParser(argparse.ArgumentParser):
    """The per-scene parser of ``sweep``/``run``: a usage error is one line (an NsimError, exit 2);
    a negative value in any float spelling (``--contraction -1e-3``) is a value, as in ``nsim``'s."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBER

    def error(self, message: str):
        raise NsimError(f"{self.prog}: {message}")


def _parse_rest(parser: argparse.ArgumentParser, rest: list) -> argparse.Namespace | None:
    """``parser.parse_args(rest)``; None after ``--help`` (printed)."""
    try:
        return parser.parse_args(rest)
    except SystemExit as exc:
        if exc.code:
            raise
        return None


def add_scene_options(parser: argparse.ArgumentParser, specs: dict, title: str) -> None:
    """One flag per scene option (``--cell-radius 5.1``, ``--no-linear-control``, ``--semi-axes A B C``),
    defaults suppressed so only the options given appear: the one builder behind ``nsim scene sweep``
    and ``nsim scene run``."""
    g = parser.add_argument_group(title)
    for spec in specs.values():
        flag = "--" + spec.name.replace("_", "-")
        shown = spec.default if not isinstance(spec.default, tuple) else " ".join(map(str, spec.default))
        if spec.kind is bool:
            g.add_argument(flag, dest=spec.name, action=argparse.BooleanOptionalAction, default=argparse.SUPPRESS,
                           help=f"default {shown}")
        elif isinstance(spec.default, tuple) or spec.length:
            g.add_argument(flag, dest=spec.name, type=float, nargs=spec.length or "+", default=argparse.SUPPRESS,
                           metavar="V", help=f"default {shown}")
        else:
            def conv(text, spec=spec):
                try:
                    return spec.parse(text)
                except NsimError as exc:
                    raise argparse.ArgumentTypeError(str(exc)) from None
            g.add_argument(flag, dest=spec.name, type=conv, default=argparse.SUPPRESS, metavar=spec.kind.__name__.upper(),
                           help=f"default {shown}")


def _add_malloc_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--keep-freed-memory", action=argparse.BooleanOptionalAction, default=True,
                        help="serve allocations from the heap and keep freed pages for reuse "
                             "(lattice._lib.memory.keep_freed_memory; default on: most of the system time of large "
                             "runs is the kernel mapping fresh temporaries)")


def _sweep_parser(scene: str, specs: dict, nsim: bool) -> argparse.ArgumentParser:
    """The options of ``nsim scene sweep SCENE``: an NSIM scene's are ``scene run``'s, a
    MODULE:FUNCTION scene's are read from its signature; then the sweep's own."""
    if nsim:
        p = _OneLineParser(prog=f"nsim scene sweep {scene}",
                           description=f"Sweep {scene} as `nsim scene run {scene}` runs it: one task per seed and "
                                       "--set combination, its record in DIR/records.")
        _add_preset_options(p)
        add_scene_options(p, specs, "scene options (override the preset's keys in every task; shown: the default "
                                    "preset's)")
        _add_cache_options(p, "default DIR/cache; one for every task, so the reference curve and macro box are "
                              "computed once")
        _add_reference_workers_option(p)
    else:
        p = _OneLineParser(prog=f"nsim scene sweep {scene}",
                           description=f"Sweep {scene}: one task per seed and --set combination.")
        add_scene_options(p, specs, "scene options (the same for every task; default: the scene's own)")
    s = p.add_argument_group("sweep")
    s.add_argument("--seeds", type=int, nargs="+", required=True, metavar="S", help="one task per seed (and set)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2",
                   help=f"vary {'a preset key' if nsim else 'a scene option'} over comma-separated values "
                        "(repeatable: every combination)")
    s.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="tasks run at once: local processes or Dask LocalCluster workers (default 1)"
                        + ("; each task's reference runs on its own --workers processes" if nsim else ""))
    s.add_argument("--scheduler", default="processes", metavar="processes|dask|ADDRESS",
                   help="a process pool, a Dask LocalCluster, or the address of a Dask scheduler")
    s.add_argument("--threads-per-worker", type=int, default=None,
                   help="BLAS/OpenMP threads per task (default: CPU count / jobs, at least 1)")
    s.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="folder of the per-task result files" + (", the records (DIR/records) and the default "
                                                                 "cache (DIR/cache)" if nsim else ""))
    s.add_argument("--json", action="store_true", help="print one JSON object (tasks and aggregate)")
    _add_malloc_option(s)
    return p


def _parse_sets(items, specs: dict) -> dict:
    grid = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip().lstrip("-").replace("-", "_")
        if not sep or not key or not values.strip():
            raise NsimError(f"--set expects KEY=V1,V2,..., got {item!r}")
        if key not in specs:
            raise NsimError(f"--set {key}: not an option of this scene (options: {', '.join(specs)})")
        if specs[key].length:
            raise NsimError(f"--set {key}: a {specs[key].length}-number option cannot be varied by --set")
        if key in grid:
            raise NsimError(f"--set {key} given twice")
        grid[key] = [specs[key].parse(v) for v in values.split(",")]
    return grid


def _nsim_sweep_args(ns, flags: dict, grid: dict) -> dict:
    """The keywords of :func:`lattice.run.run_scene_sweep` that ``scene run``'s flags give."""
    params = _scene_params(ns.param)
    for k in flags:
        if k in params:
            raise NsimError(f"{k} is given both as --{k.replace('_', '-')} and as --param {k}=...; give it once")
    params.update(flags)
    for k in grid:
        if k in params:
            raise NsimError(f"{k} is given both as --param {k}=... and in --set; give it once")
    if ns.workers < 1:
        raise NsimError(f"--workers must be >= 1, got {ns.workers}")
    if ns.no_cache and ns.cache is not None:
        raise NsimError("--cache and --no-cache exclude each other")
    return dict(law=ns.law, domain=domain_from_args(ns), params=params, grid=grid, cache_dir=ns.cache,
                use_cache=not ns.no_cache, workers=ns.workers)


def _scene_sweep(args) -> int:
    from tqdm import tqdm

    if args.scene is None:
        raise NsimError(f"name a scene: {', '.join(REGISTRY)} (or MODULE:FUNCTION, e.g. "
                        "lattice.scenes.builders:pinned_sphere)")
    nsim = args.scene in REGISTRY
    if not nsim and ":" not in args.scene:
        raise NsimError(f"unknown scene {args.scene!r}; scenes: {', '.join(REGISTRY)} (or MODULE:FUNCTION, e.g. "
                        "lattice.scenes.builders:pinned_sphere)")
    specs = preset_options(args.scene) if nsim else scene_parameters(args.scene)
    ns = _parse_rest(_sweep_parser(args.scene, specs, nsim), args.rest)
    if ns is None:
        return 0
    flags = {k: (list(v) if isinstance(v, list) else v) for k, v in vars(ns).items() if k in specs}
    grid = _parse_sets(ns.set, specs)
    for k in grid:
        if k in flags:
            raise NsimError(f"{k} is given both as --{k.replace('_', '-')} and in --set; give it once")
    if ns.jobs is not None and ns.jobs < 1:
        raise NsimError(f"--jobs must be >= 1, got {ns.jobs}")
    if ns.threads_per_worker is not None and ns.threads_per_worker < 1:
        raise NsimError(f"--threads-per-worker must be >= 1, got {ns.threads_per_worker}")
    local = ns.scheduler in ("processes", "dask")
    if not local and ns.jobs is not None:
        raise NsimError("--jobs sizes a local pool; a Dask scheduler address brings its own workers")
    jobs = ns.jobs if ns.jobs is not None else 1 if local else None
    if nsim:
        kw = _nsim_sweep_args(ns, flags, grid)
        total = len(scene_tasks_of(args.scene, ns.preset, ns.seeds, law=kw["law"], domain=kw["domain"],
                                   params=kw["params"], grid=grid))      # refused here, before any work
    else:
        tasks = expand_tasks(args.scene, ns.seeds, flags, grid)
        total = len(tasks)
    bar = tqdm(total=total, desc=args.scene, unit="task", file=sys.stderr, disable=None)
    seen = {"computed": 0, "reused": 0, "failed": 0}

    def progress(report, done, total):
        seen[report.status] += 1
        bar.set_postfix(seen, refresh=False)
        bar.update(1)

    common = dict(out=ns.out, scheduler=ns.scheduler, threads_per_worker=ns.threads_per_worker, callback=progress,
                  keep_freed_memory=ns.keep_freed_memory)
    try:
        with _progress_on_stderr(False):
            if nsim:
                result = run_scene_sweep(args.scene, ns.preset, seeds=ns.seeds, jobs=jobs, command=command_line(),
                                         **kw, **common)
            else:
                result = run_sweep(args.scene, tasks, workers=jobs, **common)
    finally:
        bar.close()
    summary = result.summary()
    summary["jobs"] = summary.pop("workers")
    summary["command"] = command_line()
    if nsim:
        cache = None if not kw["use_cache"] else str(kw["cache_dir"] or ns.out / "cache")
        summary.update(preset=ns.preset, reference_workers=ns.workers, records=str(ns.out / "records"), cache=cache)
    unconverged = sum(t.success is False for t in result.tasks)
    if ns.json:
        dump_json(summary)
    else:
        _print_sweep(summary, result, grid, unconverged)
    return 0 if result.success and unconverged == 0 else 1


def _print_sweep(summary: dict, result, grid: dict, unconverged: int) -> None:
    c = result.counts
    preset = f" ({summary['preset']})" if "preset" in summary else ""
    where = f"results in {result.out}" + (f", records in {summary['records']}, cache {summary['cache']}"
                                          if "records" in summary else "")
    print(f"sweep {result.scene}{preset}: {len(result.tasks)} tasks ({c['computed']} computed, {c['reused']} "
          f"reused, {c['failed']} failed, {unconverged} not converged) in {result.wall_s:.1f} s on "
          f"{result.scheduler} ({result.workers or '?'} jobs x {result.threads_per_worker} threads); {where}")
    for t in result.tasks:
        if t.status == "failed":
            print(f"  FAILED seed {t.seed} {t.params}: {t.message}")
    for g in result.aggregate:
        varied = {k: g["params"][k] for k in grid}
        print(f"  {varied or 'all'}: {g['n']} seeds {g['seeds']}; mean, standard deviation, 95 % interval")
        for key, st in g["scalars"].items():
            if "timings" in key or key.endswith("wall_s"):
                continue
            spread = "" if st["ci95"] is None else \
                f"  {st['std']:<10.3g} [{st['ci95'][0]:.6g}, {st['ci95'][1]:.6g}]"
            print(f"    {key:56s} {st['mean']:<12.6g}{spread}")


# ----------------------------------------------------------------------------- scene
def register_scene(subparsers) -> None:
    p = subparsers.add_parser("scene", help="run the paper's 3D lattice experiments and check NSIM on them (SI §2-3)",
                              description="Run a lattice scene end to end: build, relax, probe, infer the "
                                          "stress with NSIM and compare it with the true stress and the controls.")
    sub = p.add_subparsers(dest="scene_command", metavar="ACTION")
    _register_sweep(sub)
    lst = sub.add_parser("list", help="list the scenes and their presets")
    lst.add_argument("--json", action="store_true", help="print one JSON object")
    lst.set_defaults(handler=_scene_list)
    run = sub.add_parser("run", help="run one scene at a preset",
                         usage="nsim scene run NAME [--preset P] [scene options] [--param K=V ...] [--law L] "
                               "[--seed S] [--out DIR] [--json] ...",
                         description="Scenes: " + ", ".join(PRESETS) + ". Reference curves and calibrations "
                                     "are computed once per (law, parameters, seeds) and reused from the cache. "
                                     "`nsim scene run NAME --help` lists the scene's options (--radius, "
                                     "--contraction, --probes, ...: the preset's keys).")
    run.add_argument("scene", nargs="?", metavar="NAME", help="the scene (see `nsim scene list`)")
    _add_run_options(run)
    run.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    p.set_defaults(handler=lambda args: (p.print_help(), 2)[1])
    run.set_defaults(handler=_scene_run)


def _add_run_options(run: argparse.ArgumentParser) -> None:
    """The options of ``nsim scene run`` that every scene has (the scene's own come from its preset)."""
    _add_preset_options(run)
    run.add_argument("--seed", type=int, default=0, help="network seed of the scene (reference seeds are fixed)")
    run.add_argument("--out", type=Path, default=None,
                     help="directory for NAME.json (every number with its uncertainty), NAME.npz, NAME.vtu "
                          "(the relaxed network, lattice.run.vtk), figures")
    _add_cache_options(run, "default OUT/cache, else $NSIM_CACHE or ~/.cache/nsim/lattice")
    run.add_argument("--record", type=Path, default=None, metavar="DIR",
                     help="also store the run as a record (DIR/NAME/PRESET/seed-S.json and .npz: the summary and "
                          "the per-probe arrays that `nsim verify --scenes --records DIR` reads)")
    run.add_argument("--figures", action="store_true", help="write the scene's figures (PNG) to --out")
    run.add_argument("--json", action="store_true", help="print one JSON object (the summary)")
    run.add_argument("--quiet", action="store_true",
                     help="no progress lines on stderr (reference realisations, macro strain steps, phases)")
    _add_reference_workers_option(run)
    _add_malloc_option(run)


def _add_preset_options(run: argparse.ArgumentParser) -> None:
    """``--preset``, ``--law``, ``--domain``, ``--param``: what ``scene run`` and ``scene sweep`` run."""
    run.add_argument("--preset", default="default", choices=["paper", "default", "quick"],
                     help="paper = the SI's parameters; default = the smallest that resolves the claims "
                          "(docs/nsim3d.md); quick = for tests")
    run.add_argument("--law", default=None, metavar="NAME|EXPR",
                     help="spring law (catalog name or expression in x; default exp(mu*x) - 1)")
    run.add_argument("--domain", metavar="LO,HI", help=DOMAIN_HELP)
    run.add_argument("--param", action="append", metavar="K=V",
                     help="override a preset parameter (radius=20.5, probes=100; lists as 0.01,0.05) or set a "
                          "law parameter; repeatable (a preset key can also be given as its own flag, not both)")


def _add_cache_options(run: argparse.ArgumentParser, default: str) -> None:
    run.add_argument("--cache", type=Path, default=None,
                     help=f"cache of reference curves and calibrations ({default})")
    run.add_argument("--no-cache", action="store_true", help="compute the reference and calibration afresh, store nothing")


def _add_reference_workers_option(run: argparse.ArgumentParser) -> None:
    run.add_argument("--workers", type=int, default=1, metavar="N",
                     help="compute the reference curve's realisations on N processes (default 1; a cached "
                          "reference is read, not recomputed), while the macro box and the scene go on beside "
                          "them in this process. The fixed count does not depend on N; with "
                          "--reference-target the realisations are added N at a time")


def preset_options(scene: str) -> dict:
    """The preset keys of ``scene`` as settable options (:class:`lattice.run.ParamSpec`; the
    type of each from its presets' values, the ``default`` preset's value shown)."""
    presets = PRESETS[scene]
    out = {}
    for key in dict.fromkeys(k for values in presets.values() for k in values):
        value = presets.get("default", {}).get(key, next(v[key] for v in presets.values() if key in v))
        if isinstance(value, tuple):
            lengths = {len(v[key]) for v in presets.values() if key in v}
            out[key] = ParamSpec(key, float, value, lengths.pop() if len(lengths) == 1 else None)
        else:
            kind = (bool if isinstance(value, bool) else int if isinstance(value, int) else
                    str if isinstance(value, str) else float)
            out[key] = ParamSpec(key, kind, value)
    return out


def _run_parser(scene: str, specs: dict, defaults: dict) -> argparse.ArgumentParser:
    p = _OneLineParser(prog=f"nsim scene run {scene}",
                       description=f"Run {scene} at a preset; the scene options override its keys.")
    _add_run_options(p)
    p.set_defaults(**defaults)
    add_scene_options(p, specs, "scene options (override the preset's keys; shown: the default preset's)")
    return p


def _scene_list(args) -> int:
    if args.json:
        dump_json({name: {"help": REGISTRY[name].description, "presets": PRESETS[name]} for name in PRESETS})
        return 0
    for name in PRESETS:
        print(f"{name:24s} {REGISTRY[name].description}  [presets: {', '.join(PRESETS[name])}]")
    return 0


def _scene_params(pairs) -> dict:
    out: dict = {}
    for pair in pairs or ():
        name, sep, value = pair.partition("=")
        try:
            if not sep or not name.strip():
                raise ValueError
            vals = tuple(float(v) for v in value.split(","))
        except ValueError:
            raise NsimError(f"--param expects NAME=VALUE with a number (or numbers separated by commas), "
                            f"got {pair!r}") from None
        out[name.strip()] = vals[0] if len(vals) == 1 else vals
    return out


def _cache_dir(args) -> Path | None:
    if args.no_cache:
        if args.cache is not None:
            raise NsimError("--cache and --no-cache exclude each other")
        return None
    if args.cache is not None:
        return args.cache
    if args.out is not None:
        return args.out / "cache"
    return default_scene_cache()


_SUMMARY_KEYS = ("success", "message", "flags", "max_bond_strain", "decay_exponent", "decay_exponent_ci",
                 "decay_exponent_lame", "decay_exponent_power_plus_constant", "decay_exponent_nsim",
                 "decay_exponent_linear_control", "linear_control_flags",
                 "decay_exponent_equilibrium_frame", "regression_exponent", "regression_prefactor", "rho_klin_r",
                 "rho_sigma_r", "rho_klin_sigma", "within_factor_2", "calibration_a", "calibration_a_err",
                 "regression_true_on_nsim_exponent", "regression_true_on_nsim_prefactor",
                 "outside_nsim", "probes", "k0", "max_local_residual", "max_bond_force", "body_force_residual",
                 "body_torque_residual", "stiffening_parallel", "stiffening_parallel_control",
                 "stiffening_perpendicular", "stiffening_perpendicular_control", "proportionality_prefactor",
                 "k0_err", "K0", "calibration_a_theory", "nodes", "bonds", "iterations", "energy", "max_residual",
                 "status", "frame", "relative_residual",
                 "realisations_used", "realisations_per_force", "max_log_sem")     # the reference-curve scene


@contextlib.contextmanager
def _progress_on_stderr(on: bool):
    """Show ``lattice.progress`` on stderr: INFO and up, each line with the minutes since the start,
    when ``on``; otherwise its warnings only (an unusable cache entry, a failed realisation)."""
    start = time.time()

    class _Elapsed(logging.Formatter):
        def format(self, record):
            tag = "warning: " if record.levelno >= logging.WARNING else ""
            return f"[{(record.created - start) / 60:6.1f} min] {tag}{record.getMessage()}"

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Elapsed() if on else logging.Formatter("warning: %(message)s"))
    handler.setLevel(logging.INFO if on else logging.WARNING)
    level, propagate = log.level, log.propagate
    log.addHandler(handler)
    log.setLevel(logging.INFO if on else min(level or logging.WARNING, logging.WARNING))
    log.propagate = False
    try:
        yield
    finally:
        log.removeHandler(handler)
        log.setLevel(level)
        log.propagate = propagate


def _scene_run(args) -> int:
    if args.scene is None:
        raise NsimError("name a scene: " + ", ".join(PRESETS))
    if args.scene not in PRESETS:
        raise NsimError(f"unknown scene {args.scene!r}; scenes: {', '.join(PRESETS)}")
    specs = preset_options(args.scene)
    outer = {k: v for k, v in vars(args).items() if k not in ("rest", "handler", "scene")}
    ns = _parse_rest(_run_parser(args.scene, specs, outer), args.rest)
    if ns is None:
        return 0
    ns.scene, ns.handler = args.scene, args.handler
    args = ns
    if args.figures and args.out is None:
        raise NsimError("--figures needs --out DIR")
    params = _scene_params(args.param)
    flags = {k: (tuple(v) if isinstance(v, list) else v) for k, v in vars(args).items() if k in specs}
    for k in flags:
        if k in params:
            raise NsimError(f"{k} is given both as --{k.replace('_', '-')} and as --param {k}=...; give it once")
    params.update(flags)
    if args.keep_freed_memory:
        keep_freed_memory()
    if args.workers < 1:
        raise NsimError(f"--workers must be >= 1, got {args.workers}")
    with _progress_on_stderr(not args.quiet):
        run = run_scene(args.scene, args.preset, law=args.law, params=params, seed=args.seed,
                        cache_dir=_cache_dir(args), domain=domain_from_args(args), workers=args.workers)
    full = run.to_dict()
    full["command"] = command_line()
    summary = {"scene": run.scene, "preset": run.preset, "seed": run.seed}
    summary.update({k: full[k] for k in _SUMMARY_KEYS if k in full})
    summary.update({"wall_s": full["wall_s"], "timings": full["timings"]})
    summary["peak_memory_mb"] = full["peak_memory_mb"] = peak_memory_mb()
    import resource                 # POSIX only: imported where a run needs it, not when nsim starts
    u = resource.getrusage(resource.RUSAGE_SELF)
    summary["cpu_s"] = full["cpu_s"] = round(u.ru_utime + u.ru_stime, 2)       # of the whole process
    summary["keep_freed_memory"] = full["keep_freed_memory"] = bool(args.keep_freed_memory)
    if args.out is not None:
        write_atomic(args.out / f"{run.scene}.json", json.dumps(full, indent=1, default=str).encode())
        buf = io.BytesIO()
        np.savez_compressed(buf, **run.arrays)
        write_atomic(args.out / f"{run.scene}.npz", buf.getvalue())
        if run.scene_result is not None:
            summary["vtk"] = str(write_scene_vtk(args.out / f"{run.scene}.vtu", run.scene_result))
        if args.figures:
            summary["figures"] = [str(p) for p in write_figures(run, args.out)]
    if args.record is not None:
        summary["record"] = [str(p) for p in write_record(run, args.record, full["command"])]
    if args.json:
        dump_json(summary)
    else:
        print(f"{run.scene} ({run.preset}, seed {run.seed}): {run.message}")
        for k in _SUMMARY_KEYS[2:]:
            v = summary.get(k)
            if v is not None and not isinstance(v, (dict, list)) and k != "frame":
                print(f"  {k:36s} {v:.4g}" if isinstance(v, float) else f"  {k:36s} {v}")
            elif isinstance(v, list):
                print(f"  {k:36s} [{', '.join(f'{x:.4g}' if isinstance(x, float) else str(x) for x in v)}]")
            elif isinstance(v, dict):
                print(f"  {k:36s} " + ", ".join(f"{a}: {b:.4g}" if isinstance(b, float) else f"{a}: {b}"
                                                  for a, b in v.items()))
        print(f"  wall {run.wall_s:.1f} s; timings {run.timings}")
        if args.out is not None:
            print(f"  wrote {args.out / (run.scene + '.json')} and {args.out / (run.scene + '.npz')}"
                  + (f" and {summary['vtk']}" if "vtk" in summary else ""))
    return 0 if run.success else 1
