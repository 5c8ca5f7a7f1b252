"""Faces of the numeric side: ``nsim stability`` and ``nsim bench-feff``.

``nsim bench-feff`` is the one command that regenerates ``docs/benchmarks/feff.md``
(+ ``.json``), the stability map ``docs/feff_stability.png`` and the speed-vs-accuracy
chart ``docs/feff_speed_accuracy.png``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from .atomic import write_atomic
from .catalog import CATALOG
from .errors import NsimError

__all__ = ["register_stability", "register_bench", "TARGETS"]

# issue 3: stresses/s on one core at max relative error <= 1e-12 over sigma in [1e-12, 1e6]
TARGETS = {"quintic": 2e6, "exponential": 2e7}
TARGET_ERROR = 1e-12
SERIES_RANGE = 1e-4      # the speed chart judges truncated series on sigma <= this
_DEFAULT_LAWS = [n for n in CATALOG if n != "linear"]


def _laws(names, domain: str | None = None):
    from .domain import parse_domain
    from .laws import Law
    if domain is not None and not names:
        raise NsimError("--domain applies to the laws given with --law; give at least one")
    dom = None if domain is None else parse_domain(domain)
    out = []
    for n in names or _DEFAULT_LAWS:
        try:
            out.append(Law(n, domain=dom))
        except NsimError as exc:
            raise NsimError(f"--law {n!r}: {exc}") from None
    return out


# ---------------------------------------------------------------------------- figures
_STYLE = {"auto": ("k", "-", 2.2), "root (float64)": ("tab:blue", "-", 1.4),
          "root (naive float64)": ("tab:red", "--", 1.2), "closed (stable)": ("tab:green", "-", 1.2),
          "closed (sympy.solve)": ("tab:olive", ":", 1.6)}


def _style(name: str, i: int):
    if name in _STYLE:
        return _STYLE[name]
    if name.startswith("series"):
        return (f"C{4 + i % 4}", "-.", 1.0)
    return ("tab:purple" if "15" in name else "tab:pink", ":", 1.4)


def plot_stability(maps, path: Path) -> None:
    """One panel per law: relative error of every method against sigma."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = len(maps)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.8 * rows), squeeze=False)
    floor = 1e-17
    for ax, m in zip(axes.flat, maps):
        for i, (name, r) in enumerate(m.methods.items()):
            if not np.isfinite(r.rel_error).any():
                continue
            c, ls, lw = _style(name, i)
            e = np.clip(np.where(np.isfinite(r.rel_error), r.rel_error, np.nan), floor, 1e3)
            ax.plot(m.sigma, e, color=c, ls=ls, lw=lw, label=name)
            bad = (r.failure >= 2) & (r.failure <= 4)
            if bad.any():
                ax.plot(m.sigma[bad], np.full(bad.sum(), 1e3), "x", color=c, ms=5)
        ax.axhline(m.tol, color="0.4", lw=0.8)
        ax.set(xscale="log", yscale="log", ylim=(floor / 2, 3e3), title=m.law_name,
               xlabel="stress σ", ylabel="relative error of F_eff")
        ax.text(m.sigma[0], m.tol * 3, f"tol {m.tol:g}", fontsize=7, color="0.4")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    seen: dict = {}
    for ax in axes.flat[:n]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=6, fontsize=8, frameon=False)
    fig.suptitle(f"Stability map of F_eff (reference: {maps[0].reference_digits}-digit mpmath); "
                 "× = overflow / no convergence / out of domain, plotted at the top", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.96))
    _save(fig, path)


def plot_speed_accuracy(maps, path: Path) -> None:
    """Time per evaluation against the worst error over the grid, every method and law."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    markers = "os^vD<>ph*PXd8"
    names = list(dict.fromkeys(k for m in maps for k in m.methods))
    labelled = set()
    for j, m in enumerate(maps):
        for i, name in enumerate(names):
            r = m.methods.get(name)
            if r is None or not np.isfinite(r.seconds_per_point):
                continue
            e = r.rel_error
            if name.startswith("series"):     # a local method: judged where it is meant to be used
                e = e[m.sigma <= SERIES_RANGE]
            e = e[np.isfinite(e)]
            if not e.size:
                continue
            ax.plot(r.seconds_per_point, min(max(float(e.max()), 1e-17), 1e2), markers[i % len(markers)],
                    color=f"C{j}", ms=7, alpha=0.85, label=None if name in labelled else name)
            labelled.add(name)
    for j, m in enumerate(maps):
        ax.plot([], [], "s", color=f"C{j}", label=m.law_name)
    ax.axhline(TARGET_ERROR, color="0.4", lw=0.8)
    ax.axvline(1 / 2e6, color="0.6", lw=0.8, ls="--")
    ax.axvline(1 / 2e7, color="0.6", lw=0.8, ls=":")
    ax.axhspan(1.0, 3e2, color="0.92", zorder=0)
    ax.text(1.1e-8, 3.0, "no digits left (error clipped at 1e2)", fontsize=7, color="0.35")
    ax.set(xscale="log", yscale="log", xlabel="seconds per stress (one core, 20,000 stresses per call)",
           ylabel=f"max relative error, σ ∈ [1e-12, 1e8] (series: σ ≤ {SERIES_RANGE:g})",
           title="Speed vs accuracy of F_eff methods (targets: 1e-12; 2e6/s and 2e7/s)")
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    fig.tight_layout()
    _save(fig, path)


def _save(fig, path: Path) -> None:
    import io
    import matplotlib.pyplot as plt
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    write_atomic(path, buf.getvalue())


# ---------------------------------------------------------------------------- stability
def register_stability(subparsers) -> None:
    p = subparsers.add_parser("stability", help="where each F_eff method can be trusted (error vs 50-digit mpmath)",
                              description="Relative error of every F_eff method against a high-precision "
                                          "reference over sigma, and where each fails.")
    p.add_argument("--law", action="append", help="catalog name or expression (repeatable; default: catalog)")
    p.add_argument("--domain", metavar="LO,HI", help="domain of every --law (inf allowed, e.g. -inf,1); "
                                                      "default: each law's natural domain")
    p.add_argument("--points", type=int, default=61, help="grid points from 1e-12 to 1e8 (default 61)")
    p.add_argument("--digits", type=int, default=50, help="reference digits (default 50)")
    p.add_argument("--tol", type=float, default=1e-12, help="relative error that counts as trusted")
    p.add_argument("--figure", type=Path, help="also write the stability map PNG here")
    p.add_argument("--json", action="store_true", help="print the full map as JSON")
    p.set_defaults(handler=_stability)


def _compute_maps(laws, points: int, digits: int, tol: float, desc: str):
    from tqdm import tqdm
    from .stability import stability_map
    maps = []
    sigma = np.logspace(-12, 8, points)
    with tqdm(total=len(laws), desc=desc, file=sys.stderr, leave=False) as bar:
        for law in laws:
            bar.set_postfix_str(law.name)
            maps.append(stability_map(law, sigma=sigma, reference_digits=digits, tol=tol,
                                      progress=lambda name: bar.set_postfix_str(f"{law.name}: {name}")))
            bar.update()
    return maps


def _stability(args) -> int:
    from .cli import dump_json
    if args.points < 3 or args.digits < 20 or not args.tol > 0:
        raise NsimError("--points must be >= 3, --digits >= 20 and --tol > 0")
    maps = _compute_maps(_laws(args.law, args.domain), args.points, args.digits, args.tol, "stability")
    if args.figure:
        plot_stability(maps, args.figure)
    if args.json:
        dump_json([m.as_dict() for m in maps])
        return 0
    for m in maps:
        print(f"{m.law_name}  (tol {m.tol:g}, reference {m.reference_digits} digits)")
        for name, r in m.methods.items():
            trusted = ", ".join(f"[{a:.2g}, {b:.2g}]" for a, b in r.trusted) or "nowhere"
            extra = f"  ({r.note})" if r.note else ""
            print(f"  {name:22s} max err {r.max_error:9.2e}  {r.seconds_per_point:9.2e} s/pt  trusted {trusted}{extra}")
    return 0


# ---------------------------------------------------------------------------- benchmark
def register_bench(subparsers) -> None:
    p = subparsers.add_parser("bench-feff", help="F_eff throughput and accuracy; writes docs/benchmarks/feff.md "
                                                 "and the stability / speed-accuracy figures",
                              description="Throughput (stresses/s on one core, median of repeats) and max "
                                          "relative error vs 50-digit mpmath over sigma in [1e-12, 1e6] for "
                                          "each catalog law; regenerates the docs figures.")
    p.add_argument("--law", action="append", help="catalog name or expression (repeatable; default: catalog)")
    p.add_argument("--n", type=int, default=1_000_000, help="stresses per timed call (default 1e6)")
    p.add_argument("--repeats", type=int, default=5, help="timed repeats (median reported)")
    p.add_argument("--accuracy-points", type=int, default=300, help="points checked against mpmath")
    p.add_argument("--out", type=Path, default=Path("docs/benchmarks"), help="where feff.md/.json go")
    p.add_argument("--figures", type=Path, default=Path("docs"), help="where the PNGs go ('' to skip)")
    p.add_argument("--map-points", type=int, default=41, help="grid points of the stability map")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.set_defaults(handler=_bench)


def _machine() -> dict:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    threads = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                              "OPENBLAS_CORETYPE") if os.environ.get(k)}
    try:
        from threadpoolctl import threadpool_info
        pools = [{"api": p.get("internal_api"), "threads": p.get("num_threads")} for p in threadpool_info()]
    except Exception:
        pools = []
    load = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    return {"cpu": cpu, "cores_visible": os.cpu_count(), "load_average_1_5_15min": load,
            "python": platform.python_version(),
            "numpy": np.__version__, "platform": platform.platform(), "thread_env": threads,
            "threadpools": pools, "pinned_to_one_core": hasattr(os, "sched_setaffinity")}


def _bench(args) -> int:
    from tqdm import tqdm
    from .cli import dump_json
    from .numeric import evaluate, prepare
    from .stability import reference
    if args.n < 1000 or args.repeats < 1 or args.accuracy_points < 10:
        raise NsimError("--n must be >= 1000, --repeats >= 1, --accuracy-points >= 10")
    laws = _laws(args.law)
    command = " ".join(["nsim bench-feff", *(shlex.quote(a) for a in sys.argv[2:])])
    old_affinity = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if old_affinity:
        os.sched_setaffinity(0, {min(old_affinity)})     # one core
    rng = np.random.default_rng(20261213)
    rows = []
    try:
        for law in tqdm(laws, desc="bench-feff", file=sys.stderr, leave=False):
            top = min(1e6, law.sigma_max * (1 - 1e-9))
            s = 10 ** rng.uniform(-12, math.log10(top), args.n)
            t0 = time.perf_counter()
            prepare(law)
            prep = time.perf_counter() - t0
            row = {"law": law.name, "expression": str(law.f), "prepare_s": prep}
            for method in ("auto", "root"):
                evaluate(law, s[:1000], errors="flag", method=method)
                times = []
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    res = evaluate(law, s, errors="flag", method=method)
                    times.append(time.perf_counter() - t0)
                row[f"{method}_stresses_per_s"] = args.n / float(np.median(times))
                if method == "auto":
                    routes, counts = np.unique(res.route, return_counts=True)
                    from .numeric import ROUTE_NAMES
                    row["routes"] = {ROUTE_NAMES[int(r)]: int(c) for r, c in zip(routes, counts)}
                    row["all_ok"] = bool(res.success)
            # accuracy: a log grid over the whole range plus random points of the timed array
            k = args.accuracy_points
            check = np.unique(np.concatenate([np.logspace(-12, math.log10(top), k // 2),
                                              rng.choice(s, k - k // 2, replace=False)]))
            ref = reference(law, check, 50)
            res = evaluate(law, check, errors="flag", estimate_error=True)
            err = np.abs(res.feff - ref) / ref
            row["max_rel_error"] = float(np.nanmax(err))
            row["worst_sigma"] = float(check[int(np.nanargmax(err))])
            row["max_error_estimate"] = float(np.max(res.error_estimate))
            row["estimate_bounds_error"] = bool(np.all(err <= res.error_estimate))
            rows.append(row)
    finally:
        if old_affinity:
            os.sched_setaffinity(0, old_affinity)
    verdicts = []
    for name, target in TARGETS.items():
        row = next((r for r in rows if r["law"] == name), None)
        if row is None:
            continue
        speed, err = row["auto_stresses_per_s"], row["max_rel_error"]
        verdicts.append({"law": name, "target_per_s": target, "measured_per_s": speed,
                         "speed_ratio": speed / target, "max_rel_error": err,
                         "met": bool(speed >= target and err <= TARGET_ERROR)})
    report = {"command": command, "machine": _machine(), "n": args.n, "repeats": args.repeats,
              "sigma_range": [1e-12, 1e6], "rows": rows, "targets": verdicts,
              "date": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
    figures = {}
    if str(args.figures):
        maps = _compute_maps(laws, args.map_points, 50, TARGET_ERROR, "stability map")
        figures = {"stability": str(args.figures / "feff_stability.png"),
                   "speed_accuracy": str(args.figures / "feff_speed_accuracy.png")}
        plot_stability(maps, Path(figures["stability"]))
        plot_speed_accuracy(maps, Path(figures["speed_accuracy"]))
        report["stability"] = {m.law_name: {k: {"max_error": v.max_error, "seconds_per_point": v.seconds_per_point,
                                                "trusted": v.trusted, "note": v.note}
                                            for k, v in m.methods.items()} for m in maps}
    report["figures"] = figures
    write_atomic(args.out / "feff.json", json.dumps(report, indent=2, default=str) + "\n")
    write_atomic(args.out / "feff.md", _markdown(report))
    if args.json:
        dump_json(report)
    else:
        sys.stdout.write(_markdown(report))
    return 0


def _markdown(rep: dict) -> str:
    m = rep["machine"]
    lines = [
        "# F_eff benchmark (vectorised float64 evaluator)", "",
        f"Command: `{rep['command']}`  ",
        f"Date: {rep['date']}  ",
        f"Machine: {m['cpu']}, {m['cores_visible']} cores visible, pinned to one core: {m['pinned_to_one_core']}, "
        f"load average at the end {m['load_average_1_5_15min']} (other processes share the cores: "
        "throughput varies about 2x between runs); "
        f"Python {m['python']}, numpy {m['numpy']}; thread env {m['thread_env'] or '{}'}; "
        f"thread pools {m['threadpools'] or 'n/a'}  ",
        f"Throughput: {rep['n']:,} log-uniform stresses in [1e-12, 1e6] (∩ the law's range) per call, "
        f"median of {rep['repeats']} calls, `evaluate(law, sigma, errors='flag')`. Accuracy: max relative error "
        "of F_eff against 50-digit mpmath (`feff_exact`) on a log grid plus random points of the timed array.", "",
        "| law | auto (stresses/s) | root only (stresses/s) | max rel. error | at sigma | max error estimate "
        "| estimate bounds error | routes (auto) | prepare (s) |",
        "|---|---:|---:|---:|---:|---:|:---:|---|---:|",
    ]
    for r in rep["rows"]:
        routes = ", ".join(f"{k}: {v:,}" for k, v in r["routes"].items())
        lines.append(f"| {r['law']} | {r['auto_stresses_per_s']:.3g} | {r['root_stresses_per_s']:.3g} | "
                     f"{r['max_rel_error']:.2e} | {r['worst_sigma']:.3g} | {r['max_error_estimate']:.1e} | "
                     f"{'yes' if r['estimate_bounds_error'] else 'NO'} | {routes} | {r['prepare_s']:.2f} |")
    lines += ["", "## Targets (issue 3)", "",
              "| law | target (stresses/s) | measured | ratio | max rel. error (target 1e-12) | met |",
              "|---|---:|---:|---:|---:|:---:|"]
    for v in rep["targets"]:
        lines.append(f"| {v['law']} | {v['target_per_s']:.0e} | {v['measured_per_s']:.3g} | "
                     f"{v['speed_ratio']:.2f}× | {v['max_rel_error']:.2e} | {'yes' if v['met'] else 'NO'} |")
    if rep.get("figures"):
        lines += ["", "## Figures", "",
                  f"![stability map](../{Path(rep['figures']['stability']).name})", "",
                  f"![speed vs accuracy](../{Path(rep['figures']['speed_accuracy']).name})", "",
                  "Seconds per point in the figures are measured on 20,000 stresses per call (the stability "
                  "map's own timing), so they include more per-call overhead than the 1e6-point throughput above."]
        lines += ["", "## Where each method is trusted (relative error <= 1e-12 on the map's grid)", ""]
        for law, methods in rep["stability"].items():
            lines.append(f"**{law}**: " + "; ".join(
                f"{k}: " + (", ".join(f"[{a:.2g}, {b:.2g}]" for a, b in v["trusted"]) or
                            ("n/a" if v["note"] else "nowhere"))
                for k, v in methods.items()))
            lines.append("")
    return "\n".join(lines) + "\n"
