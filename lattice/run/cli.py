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
from ..network import check_seed
from ..scenes import PRESETS, REGISTRY, SCENES, run_scene, write_figures
from .caches import default_scene_cache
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
        "sweep", help="run a scene over seeds and parameter sets (process pool or Dask), resumable",
        usage="nsim scene sweep NAME [scene options] --seeds S [S ...] [--set KEY=V1,V2 ...] [--workers N] "
              "[--scheduler processes|dask|ADDRESS] [--no-keep-freed-memory] --out DIR [--json]",
        description="One task per (seed, parameter set), each written to DIR as one JSON file named by its "
                    "parameters and the library version; a rerun reuses finished tasks and recomputes the "
                    "rest. NAME is a scene of `nsim scene list` or MODULE:FUNCTION (a function taking seed= and "
                    "returning a dict or an object with summary(), e.g. lattice.bench.decay:decay_record); "
                    "`nsim scene sweep NAME --help` lists its options.")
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


def _sweep_parser(scene: str, specs: dict) -> argparse.ArgumentParser:
    p = _OneLineParser(prog=f"nsim scene sweep {scene}",
                       description=f"Sweep {scene}: one task per seed and --set combination.")
    add_scene_options(p, specs, "scene options (the same for every task; default: the scene's own)")
    s = p.add_argument_group("sweep")
    s.add_argument("--seeds", type=int, nargs="+", required=True, metavar="S", help="one task per seed (and set)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2",
                   help="vary a scene option over comma-separated values (repeatable: every combination)")
    s.add_argument("--workers", type=int, default=None,
                   help="local processes or Dask LocalCluster workers (default: the CPU count)")
    s.add_argument("--scheduler", default="processes", metavar="processes|dask|ADDRESS",
                   help="a process pool, a Dask LocalCluster, or the address of a Dask scheduler")
    s.add_argument("--threads-per-worker", type=int, default=None,
                   help="BLAS/OpenMP threads per task (default: CPU count / workers, at least 1)")
    s.add_argument("--out", type=Path, required=True, help="folder of the per-task result files")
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


def _scene_sweep(args) -> int:
    from tqdm import tqdm

    if args.scene is None:
        raise NsimError(f"name a scene: {', '.join(SCENES)} (or MODULE:FUNCTION)")
    if args.scene not in SCENES and ":" not in args.scene:
        raise NsimError(f"unknown scene {args.scene!r}; known: {', '.join(SCENES)} (or MODULE:FUNCTION)")
    specs = scene_parameters(args.scene)
    ns = _parse_rest(_sweep_parser(args.scene, specs), args.rest)
    if ns is None:
        return 0
    params = {k: (list(v) if isinstance(v, list) else v) for k, v in vars(ns).items() if k in specs}
    grid = _parse_sets(ns.set, specs)
    for k in grid:
        if k in params:
            raise NsimError(f"{k} is given both as --{k.replace('_', '-')} and in --set; give it once")
    if ns.workers is not None and ns.workers < 1:
        raise NsimError(f"--workers must be >= 1, got {ns.workers}")
    if ns.threads_per_worker is not None and ns.threads_per_worker < 1:
        raise NsimError(f"--threads-per-worker must be >= 1, got {ns.threads_per_worker}")
    if ns.scheduler not in ("processes", "dask") and ns.workers is not None:
        raise NsimError("--workers sizes a local pool; a Dask scheduler address brings its own workers")
    if args.scene in SCENES:              # a MODULE:FUNCTION scene takes whatever seeds it likes
        for seed in ns.seeds:
            check_seed(seed, NsimError)
    tasks = expand_tasks(args.scene, ns.seeds, params, grid)
    bar = tqdm(total=len(tasks), desc=args.scene, unit="task", file=sys.stderr, disable=None)
    seen = {"computed": 0, "reused": 0, "failed": 0}

    def progress(report, done, total):
        seen[report.status] += 1
        bar.set_postfix(seen, refresh=False)
        bar.update(1)

    try:
        with _progress_on_stderr(False):
            result = run_sweep(args.scene, tasks, out=ns.out, workers=ns.workers, scheduler=ns.scheduler,
                               threads_per_worker=ns.threads_per_worker, callback=progress,
                               keep_freed_memory=ns.keep_freed_memory)
    finally:
        bar.close()
    summary = result.summary()
    summary["command"] = command_line()
    unconverged = sum(t.success is False for t in result.tasks)
    if ns.json:
        dump_json(summary)
    else:
        c = result.counts
        print(f"sweep {args.scene}: {len(result.tasks)} tasks ({c['computed']} computed, {c['reused']} reused, "
              f"{c['failed']} failed, {unconverged} not converged) in {result.wall_s:.1f} s on "
              f"{result.scheduler} ({result.workers or '?'} workers x {result.threads_per_worker} threads); "
              f"results in {ns.out}")
        for t in result.tasks:
            if t.status == "failed":
                print(f"  FAILED seed {t.seed} {t.params}: {t.message}")
        for g in result.aggregate:
            varied = {k: g["params"][k] for k in grid}
            print(f"  {varied or 'all'}: {g['n']} seeds")
            for key, st in g["scalars"].items():
                if "timings" in key or key.startswith("network.") or st["ci95"] is None:
                    continue
                print(f"    {key:28s} {st['mean']:.6g}  [{st['ci95'][0]:.6g}, {st['ci95'][1]:.6g}]")
    return 0 if result.success and unconverged == 0 else 1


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
    run.add_argument("--preset", default="default", choices=["paper", "default", "quick"],
                     help="paper = the SI's parameters; default = the smallest that resolves the claims "
                          "(docs/nsim3d.md); quick = for tests")
    run.add_argument("--law", default=None, metavar="NAME|EXPR",
                     help="spring law (catalog name or expression in x; default exp(mu*x) - 1)")
    run.add_argument("--domain", metavar="LO,HI", help=DOMAIN_HELP)
    run.add_argument("--param", action="append", metavar="K=V",
                     help="override a preset parameter (radius=20.5, probes=100; lists as 0.01,0.05) or set a "
                          "law parameter; repeatable (a preset key can also be given as its own flag, not both)")
    run.add_argument("--seed", type=int, default=0, help="network seed of the scene (reference seeds are fixed)")
    run.add_argument("--out", type=Path, default=None,
                     help="directory for NAME.json (every number with its uncertainty), NAME.npz, NAME.vtu "
                          "(the relaxed network, lattice.run.vtk), figures")
    run.add_argument("--cache", type=Path, default=None,
                     help="cache of reference curves and calibrations (default OUT/cache, else $NSIM_CACHE or "
                          "~/.cache/nsim/lattice)")
    run.add_argument("--no-cache", action="store_true", help="compute the reference and calibration afresh, store nothing")
    run.add_argument("--figures", action="store_true", help="write the scene's figures (PNG) to --out")
    run.add_argument("--json", action="store_true", help="print one JSON object (the summary)")
    run.add_argument("--quiet", action="store_true",
                     help="no progress lines on stderr (reference realisations, macro strain steps, phases)")
    run.add_argument("--workers", type=int, default=1, metavar="N",
                     help="compute the reference curve's realisations on N processes (default 1; a cached "
                          "reference is read, not recomputed), while the macro box and the scene go on beside "
                          "them in this process. The fixed count does not depend on N; with "
                          "--reference-target the realisations are added N at a time")
    _add_malloc_option(run)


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
            kind = bool if isinstance(value, bool) else int if isinstance(value, int) else float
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
