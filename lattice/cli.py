"""``nsim scene ...``: the lattice package's face (it prints; the library does not).

The benchmarks are suites of ``nsim bench`` (:mod:`lattice.bench`)."""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import tempfile
from pathlib import Path

import numpy as np

from nsim_theory.errors import NsimError

__all__ = ["register_scene"]


def _atomic_write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
    os.replace(tmp, path)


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
              "[--scheduler processes|dask|ADDRESS] --out DIR [--json]",
        description="One task per (seed, parameter set), each written to DIR as one JSON file named by its "
                    "parameters and the library version; a rerun reuses finished tasks and recomputes the "
                    "rest. NAME is a scene of `nsim scene list`; `nsim scene sweep NAME --help` lists its "
                    "options.")
    sw.add_argument("scene", nargs="?", metavar="NAME")
    sw.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    sw.set_defaults(handler=_scene_sweep)


def _sweep_parser(scene: str, specs: dict) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"nsim scene sweep {scene}",
                                description=f"Sweep {scene}: one task per seed and --set combination.")
    g = p.add_argument_group("scene options (the same for every task; default: the scene's own)")
    for spec in specs.values():
        flag = "--" + spec.name.replace("_", "-")
        if spec.kind is bool:
            g.add_argument(flag, dest=spec.name, action=argparse.BooleanOptionalAction, default=argparse.SUPPRESS,
                           help=f"default {spec.default}")
        elif spec.length:
            g.add_argument(flag, dest=spec.name, type=float, nargs=spec.length, default=argparse.SUPPRESS,
                           metavar="V", help=f"default {' '.join(map(str, spec.default))}")
        else:
            def conv(text, spec=spec):
                try:
                    return spec.parse(text)
                except NsimError as exc:
                    raise argparse.ArgumentTypeError(str(exc)) from None
            g.add_argument(flag, dest=spec.name, type=conv, default=argparse.SUPPRESS, metavar=spec.kind.__name__.upper(),
                           help=f"default {spec.default}")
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

    from .scenes import SCENES
    from .sweep import expand_tasks, run_sweep, scene_parameters
    if args.scene is None:
        raise NsimError(f"name a scene: {', '.join(SCENES)}")
    if args.scene not in SCENES:
        raise NsimError(f"unknown scene {args.scene!r}; known: {', '.join(SCENES)}")
    specs = scene_parameters(args.scene)
    ns = _sweep_parser(args.scene, specs).parse_args(args.rest)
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
    tasks = expand_tasks(args.scene, ns.seeds, params, grid)
    bar = tqdm(total=len(tasks), desc=args.scene, unit="task", file=sys.stderr, disable=None)
    seen = {"computed": 0, "reused": 0, "failed": 0}

    def progress(report, done, total):
        seen[report.status] += 1
        bar.set_postfix(seen, refresh=False)
        bar.update(1)

    try:
        result = run_sweep(args.scene, tasks, out=ns.out, workers=ns.workers, scheduler=ns.scheduler,
                           threads_per_worker=ns.threads_per_worker, callback=progress)
    finally:
        bar.close()
    summary = result.summary()
    summary["command"] = "nsim " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    unconverged = sum(t.success is False for t in result.tasks)
    if ns.json:
        from nsim_theory.cli import dump_json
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
    p = subparsers.add_parser("scene", help="run the paper's 3D lattice experiments (SI §3)",
                              description="Run a lattice scene end to end: build, minimise, probe.")
    sub = p.add_subparsers(dest="scene_command", metavar="ACTION")
    _register_sweep(sub)
    lst = sub.add_parser("list", help="list the scenes")
    lst.set_defaults(handler=_scene_list)
    run = sub.add_parser("run", help="run one scene")
    run_sub = run.add_subparsers(dest="scene", metavar="SCENE")
    h = run_sub.add_parser("homogeneous-prestrain", help="SI §3.1: shell at strain diag(g,-g/2,-g/2) along (111)")
    h.add_argument("--radius", type=float, default=15.5)
    h.add_argument("--strain", type=float, default=0.1)
    h.add_argument("--mu", type=float, default=100.0)
    h.add_argument("--fiber-length", type=int, default=12)
    _common(h)
    ps = run_sub.add_parser("pinned-sphere", help="SI §3.2: nodes within 5.1 of the centre shrunk, shell fixed")
    ps.add_argument("--radius", type=float, default=25.5)
    ps.add_argument("--contraction", type=float, default=0.55)
    ps.add_argument("--cell-radius", type=float, default=5.1)
    ps.add_argument("--mu", type=float, default=50.0)
    ps.add_argument("--fiber-length", type=int, default=22)
    ps.add_argument("--steps", type=int, default=None, help="initial load steps (default: one per 15%%)")
    _common(ps)
    ec = run_sub.add_parser(
        "ellipsoid-cell", help="Fig. 3: rigid ellipsoidal cell contracted along (111), force and torque balanced",
        description="A rigid ellipsoidal cell (the paper's 14.2 x 2.8 x 2.8, long axis along (111)) contracted "
                    "along its long axis; its six rigid degrees of freedom are minimised with the network, so "
                    "the net force and torque on it vanish. Default --radius 15.5 (about 40 s on a 2-core VM); the "
                    "paper's system is --radius 25.5 (several times longer).")
    ec.add_argument("--radius", type=float, default=15.5, help="system radius (paper: 25.5; default scaled down)")
    ec.add_argument("--contraction", type=float, default=0.5, help="fractional contraction along the long axis")
    ec.add_argument("--semi-axes", type=float, nargs=3, default=[7.1, 1.4, 1.4], metavar=("A", "B", "C"),
                    help="ellipsoid semi-axes, the first along --axis (default the paper's 7.1 1.4 1.4)")
    ec.add_argument("--axis", type=float, nargs=3, default=[1.0, 1.0, 1.0], metavar=("X", "Y", "Z"))
    ec.add_argument("--mu", type=float, default=50.0)
    ec.add_argument("--fiber-length", type=int, default=10)
    ec.add_argument("--steps", type=int, default=None, help="initial load steps (default: one per 15%%)")
    ec.add_argument("--baseline", action="store_true",
                    help="also measure k_lin at the same probes with a non-contracting cell")
    _common(ec, probes=4, probes_help="probe nodes per class (along / perpendicular to the axis, in the plane "
                                      "containing it); -1 for all")
    for q in (p, run):
        q.set_defaults(handler=lambda args, q=q: (q.print_help(), 2)[1])
    h.set_defaults(handler=_scene_run)
    ps.set_defaults(handler=_scene_run)
    ec.set_defaults(handler=_scene_run)


def _common(p: argparse.ArgumentParser, probes: int = 20,
            probes_help: str = "interior nodes to probe (k_lin, local stress)") -> None:
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--probes", type=int, default=probes, help=probes_help)
    p.add_argument("--rtol", type=float, default=1e-8, help="residual tolerance relative to the largest bond force")
    p.add_argument("--out", type=Path, default=None, help="directory for scene.json and scene.npz")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--progress", action="store_true", help="show Newton progress on stderr")


def _scene_list(args) -> int:
    from .scenes import SCENES
    for name, fn in SCENES.items():
        print(f"{name:24s} {fn.__doc__.strip().splitlines()[0]}")
    return 0


def _scene_run(args) -> int:
    from .scenes import ellipsoid_cell, homogeneous_prestrain, pinned_sphere
    if args.scene is None:
        raise NsimError("name a scene: homogeneous-prestrain, pinned-sphere or ellipsoid-cell")
    if not args.radius >= 2:
        raise NsimError(f"--radius must be >= 2, got {args.radius}")
    progress = None
    if args.progress:
        def progress(*a):
            info = a[-1]
            print(f"  {info!r}", file=sys.stderr, flush=True)
    if args.scene == "homogeneous-prestrain":
        result = homogeneous_prestrain(args.radius, args.strain, mu=args.mu, fiber_length=args.fiber_length,
                                       seed=args.seed, probes=args.probes, rtol=args.rtol, callback=progress)
    elif args.scene == "ellipsoid-cell":
        result = ellipsoid_cell(args.radius, args.contraction, semi_axes=tuple(args.semi_axes), axis=tuple(args.axis),
                                mu=args.mu, fiber_length=args.fiber_length, seed=args.seed, steps=args.steps,
                                probes=args.probes, rtol=args.rtol, baseline=args.baseline, callback=progress)
    else:
        result = pinned_sphere(args.radius, args.contraction, cell_radius=args.cell_radius, mu=args.mu,
                               fiber_length=args.fiber_length, seed=args.seed, steps=args.steps,
                               probes=args.probes, rtol=args.rtol, callback=progress)
    summary = result.summary()
    summary["command"] = "nsim " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    if args.out is not None:
        _atomic_write(args.out / "scene.json", json.dumps(summary, indent=2, default=str).encode())
        import io
        buf = io.BytesIO()
        np.savez_compressed(buf, **result.arrays())
        _atomic_write(args.out / "scene.npz", buf.getvalue())
    if args.json:
        from nsim_theory.cli import dump_json
        dump_json(summary)
    else:
        print(f"{summary['scene']}: {summary['message']}")
        print(f"  nodes {summary['nodes']}, bonds {summary['bonds']}, iterations {summary['iterations']}, "
              f"wall {summary['wall_s']:.2f} s")
        print(f"  max residual {summary['max_residual']:.3e} (relative {summary['relative_residual']:.2e}), "
              f"max bond force {summary['max_bond_force']:.4g}, energy {summary['energy']:.10g}")
        if "net_force" in summary:
            print(f"  body {summary['body_nodes']} nodes: |net force| / sum|f| {summary['relative_force']:.2e}, "
                  f"|net torque| / sum|r||f| {summary['relative_torque']:.2e}, "
                  f"rotation {summary['body_rotation_rad']:.4g} rad")
        for name, g in summary.get("k_lin_by_direction", {}).items():
            base = f", non-contracting {g['baseline_median']:.4g}" if "baseline_median" in g else ""
            print(f"  k_lin {name}: median {g['median']:.4g} [{g['min']:.4g}, {g['max']:.4g}] ({g['n']} probes){base}")
        if "k_lin" in summary:
            k, s = summary["k_lin"], summary["stress"]
            print(f"  {summary['probes']} probes: k_lin median {k['median']:.4g} [{k['min']:.4g}, {k['max']:.4g}], "
                  f"local stress median {s['median']:.4g} [{s['min']:.4g}, {s['max']:.4g}]")
        if args.out is not None:
            print(f"  wrote {args.out / 'scene.json'} and {args.out / 'scene.npz'}")
    return 0 if result.success else 1
