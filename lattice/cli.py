"""``nsim scene ...`` and ``nsim bench``: the lattice package's faces (they print; the library does not)."""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from nsim_theory.errors import NsimError

__all__ = ["register_scene", "register_bench"]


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


# ----------------------------------------------------------------------------- scene
_SCENE_HELP = {
    "homogeneous-prestrain": "SI §3.1 / Fig. 6: shell held at strain diag(g,-g/2,-g/2) along (111), a series of g",
    "pinned-sphere": "SI §3.2 / Fig. 7: a pinned ball shrunk inside a clamped sphere",
    "ellipsoid-cell": "Fig. 3: a rigid ellipsoidal cell contracted along (111), force and torque balanced",
    "reference-curve": "SI §2: the remote k_nl(F) of an unstressed network over realisations",
    "macro-calibration": "SI §3.4 / Fig. 8: a periodic box under isotropic, uniaxial, volume-conserving strain",
}


def register_scene(subparsers) -> None:
    from .scenes import PRESETS
    p = subparsers.add_parser("scene", help="run the paper's 3D lattice experiments and check NSIM on them (SI §2-3)",
                              description="Run a lattice scene end to end: build, relax, probe, infer the "
                                          "stress with NSIM and compare it with the true stress and the controls.")
    sub = p.add_subparsers(dest="scene_command", metavar="ACTION")
    lst = sub.add_parser("list", help="list the scenes and their presets")
    lst.add_argument("--json", action="store_true", help="print one JSON object")
    lst.set_defaults(handler=_scene_list)
    run = sub.add_parser("run", help="run one scene at a preset",
                         description="Scenes: " + ", ".join(PRESETS) + ". Reference curves and calibrations "
                                     "are computed once per (law, parameters, seeds) and reused from the cache.")
    run.add_argument("scene", nargs="?", metavar="NAME", help="the scene (see `nsim scene list`)")
    run.add_argument("--preset", default="default", choices=["paper", "default", "quick"],
                     help="paper = the SI's parameters; default = the smallest that resolves the claims "
                          "(docs/nsim3d.md); quick = for tests")
    run.add_argument("--law", default=None, metavar="NAME|EXPR",
                     help="spring law (catalog name or expression in x; default exp(mu*x) - 1)")
    run.add_argument("--param", action="append", metavar="K=V",
                     help="override a preset parameter (radius=20.5, probes=100; lists as 0.01,0.05) or set a "
                          "law parameter; repeatable")
    run.add_argument("--seed", type=int, default=0, help="network seed of the scene (reference seeds are fixed)")
    run.add_argument("--out", type=Path, default=None,
                     help="directory for NAME.json (every number with its uncertainty), NAME.npz, figures")
    run.add_argument("--cache", type=Path, default=None,
                     help="cache of reference curves and calibrations (default OUT/cache, else $NSIM_CACHE or "
                          "~/.cache/nsim/lattice)")
    run.add_argument("--no-cache", action="store_true", help="compute the reference and calibration afresh, store nothing")
    run.add_argument("--figures", action="store_true", help="write the scene's figures (PNG) to --out")
    run.add_argument("--json", action="store_true", help="print one JSON object (the summary)")
    for q in (p,):
        q.set_defaults(handler=lambda args, q=q: (q.print_help(), 2)[1])
    run.set_defaults(handler=_scene_run)


def _scene_list(args) -> int:
    from .scenes import PRESETS
    if args.json:
        from nsim_theory.cli import dump_json
        dump_json({name: {"help": _SCENE_HELP[name], "presets": PRESETS[name]} for name in PRESETS})
        return 0
    for name in PRESETS:
        print(f"{name:24s} {_SCENE_HELP[name]}  [presets: {', '.join(PRESETS[name])}]")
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
    return Path(os.environ.get("NSIM_CACHE", Path.home() / ".cache" / "nsim" / "lattice"))


_SUMMARY_KEYS = ("success", "message", "decay_exponent", "decay_exponent_ci", "decay_exponent_lame",
                 "decay_exponent_power_plus_constant", "decay_exponent_nsim", "decay_exponent_linear_control",
                 "decay_exponent_equilibrium_frame", "regression_exponent", "regression_prefactor", "rho_klin_r",
                 "rho_sigma_r", "rho_klin_sigma", "within_factor_2", "calibration_a", "calibration_a_err",
                 "regression_true_on_nsim_exponent", "regression_true_on_nsim_prefactor",
                 "outside_nsim", "probes", "k0", "max_local_residual", "max_bond_force", "body_force_residual",
                 "body_torque_residual", "stiffening_parallel", "stiffening_parallel_control",
                 "stiffening_perpendicular", "stiffening_perpendicular_control", "proportionality_prefactor",
                 "k0_err", "K0", "calibration_a_theory", "nodes", "bonds", "iterations", "energy", "max_residual",
                 "status", "frame")


def _scene_run(args) -> int:
    from .scenes import PRESETS, run_scene
    if args.scene is None:
        raise NsimError("name a scene: " + ", ".join(PRESETS))
    if args.scene not in PRESETS:
        raise NsimError(f"unknown scene {args.scene!r}; scenes: {', '.join(PRESETS)}")
    if args.figures and args.out is None:
        raise NsimError("--figures needs --out DIR")
    params = _scene_params(args.param)
    run = run_scene(args.scene, args.preset, law=args.law, params=params, seed=args.seed, cache_dir=_cache_dir(args))
    full = run.to_dict()
    full["command"] = "nsim " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    summary = {"scene": run.scene, "preset": run.preset, "seed": run.seed}
    summary.update({k: full[k] for k in _SUMMARY_KEYS if k in full})
    summary.update({"wall_s": full["wall_s"], "timings": full["timings"]})
    if args.out is not None:
        import io
        _atomic_write(args.out / f"{run.scene}.json", json.dumps(full, indent=1, default=str).encode())
        buf = io.BytesIO()
        np.savez_compressed(buf, **run.arrays)
        _atomic_write(args.out / f"{run.scene}.npz", buf.getvalue())
        if args.figures:
            from .scene_figures import write_figures
            summary["figures"] = [str(p) for p in write_figures(run, args.out)]
    if args.json:
        from nsim_theory.cli import dump_json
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
            print(f"  wrote {args.out / (run.scene + '.json')} and {args.out / (run.scene + '.npz')}")
    return 0 if run.success else 1


# ----------------------------------------------------------------------------- bench
def register_bench(subparsers) -> None:
    p = subparsers.add_parser("bench", help="time the lattice minimiser against scipy L-BFGS-B",
                              description="Benchmark both lattice scenes at several radii; writes "
                                          "lattice.json and lattice.md to --out.")
    p.add_argument("--radii", type=float, nargs="+", default=[8.0, 12.0, 16.0, 25.5])
    p.add_argument("--scenes", nargs="+", default=["homogeneous-prestrain", "pinned-sphere"],
                   choices=["homogeneous-prestrain", "pinned-sphere"])
    p.add_argument("--contraction", type=float, default=0.55)
    p.add_argument("--strain", type=float, default=0.1)
    p.add_argument("--mu", type=float, default=50.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-baseline", action="store_true", help="skip scipy L-BFGS-B")
    p.add_argument("--baseline-max-seconds", type=float, default=300.0)
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks"))
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=_bench)


def _bench(args) -> int:
    from .bench import machine_info, run_case
    command = "nsim " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    report = {"command": command, "machine": machine_info(),
              "started": time.strftime("%Y-%m-%d %H:%M:%S"), "cases": []}
    log = (lambda msg: print(msg, file=sys.stderr, flush=True)) if not args.json else None
    for scene in args.scenes:
        for radius in args.radii:
            row = run_case(scene, radius, contraction=args.contraction, strain=args.strain, mu=args.mu,
                           seed=args.seed, baseline=not args.no_baseline,
                           baseline_max_seconds=args.baseline_max_seconds, progress=log)
            report["cases"].append(row)
            _write_report(args.out, report)
    report["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    report["scaling"] = _scaling(report["cases"])
    _write_report(args.out, report)
    if args.json:
        from nsim_theory.cli import dump_json
        dump_json(report)
    else:
        print(_markdown(report))
    return 0


def _scaling(cases) -> dict:
    out = {}
    for scene in sorted({c["scene"] for c in cases}):
        rows = [c for c in cases if c["scene"] == scene and c["newton"]["success"]]
        if len(rows) >= 2:
            n = np.log([c["free_nodes"] for c in rows])
            t = np.log([c["newton"]["minimize_s"] for c in rows])
            out[scene] = round(float(np.polyfit(n, t, 1)[0]), 2)
    return out


def _write_report(out: Path, report: dict) -> None:
    _atomic_write(out / "lattice.json", json.dumps(report, indent=2, default=str).encode())
    _atomic_write(out / "lattice.md", _markdown(report).encode())


def _markdown(report: dict) -> str:
    m = report["machine"]
    lines = ["# Lattice minimiser benchmark", "",
             f"Command: `{report['command']}`  ", f"Started: {report['started']}"
             + (f", finished: {report['finished']}" if "finished" in report else " (running or interrupted)") + "  ",
             f"Machine: {m['cpu']}, {m['cores']} cores, {m['platform']}; Python {m['python']}, numpy {m['numpy']}, "
             f"scipy {m['scipy']}, pyamg {m['pyamg']}; BLAS env {m.get('blas_threads_env')}; "
             f"load average at start {m['load_average_at_start']}", "",
             "Residual = largest force norm on a free node, relative = residual / largest bond force. "
             "Newton time is the minimisation alone (network built once, shared by both methods). "
             "L-BFGS-B runs with ftol = gtol = 0 until it stalls (or its time cap).", "",
             "| scene | R | free nodes | Newton s | its (CG) | rel. residual | L-BFGS-B s | its | rel. residual | ratio | target |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in report["cases"]:
        nw = c["newton"]
        lb = c.get("lbfgs")
        tgt = ""
        if "target_s" in c:
            tgt = f"< {c['target_s']:g} s: {'met' if c['target_met'] else 'MISSED x' + str(c['target_excess'])}"
        elif c["scene"] == "homogeneous-prestrain" and float(c["radius"]) == 16.0 and lb:
            ok = nw["minimize_s"] <= 0.5 * lb["wall_s"]
            tgt = f"<= L-BFGS-B/2: {'met' if ok else 'MISSED x' + str(round(nw['minimize_s'] / (0.5 * lb['wall_s']), 2))}"
        lb_cells = (f"{lb['wall_s']:.1f} | {lb['iterations']} | {lb['relative_residual']:.1e}"
                    + (" (time cap)" if lb.get("stopped_by_time") else "")) if lb else "- | - | -"
        lines.append(f"| {c['scene']} ({_param_text(c['params'])}) | {c['radius']:g} | {c['free_nodes']} | "
                     f"{nw['minimize_s']:.1f} | {nw['iterations']} ({nw['cg_iterations']}) | "
                     f"{nw['relative_residual']:.1e}{'' if nw['success'] else ' FAILED'} | {lb_cells} | "
                     f"{c.get('ratio_lbfgs_over_newton', '-')} | {tgt} |")
    if report.get("scaling"):
        lines += ["", "Fitted exponent of Newton wall time against free nodes (target <= 1.3): "
                  + ", ".join(f"{k}: N^{v}" for k, v in report["scaling"].items())]
    return "\n".join(lines) + "\n"


def _param_text(p: dict) -> str:
    keys = [k for k in ("strain", "contraction", "mu", "fiber_length") if k in p]
    return ", ".join(f"{k}={p[k]}" for k in keys)
