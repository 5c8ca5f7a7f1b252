"""The ``feff`` suite: F_eff throughput and accuracy of the float64 evaluator, and the stability map.

Throughput is stresses/s on one core (median of repeats) of ``evaluate(law, sigma,
errors="flag")``; accuracy is the max relative error against 50-digit mpmath on a log grid
plus random points of the timed array. Charts: the stability map (every method's error
over sigma) and speed against accuracy (seconds per stress against the worst error).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..catalog import CATALOG
from . import Suite, table

__all__ = ["SUITE", "run", "render", "TARGETS", "TARGET_ERROR"]

# the targets: stresses/s on one core at max relative error <= 1e-12 over sigma in [1e-12, 1e6]
TARGETS = {"quintic": 2e6, "exponential": 2e7}
TARGET_ERROR = 1e-12
LAWS = [n for n in CATALOG if n != "linear"]
FULL = {"n": 1_000_000, "repeats": 5, "accuracy_points": 300, "map_points": 41}
QUICK = {"n": 20_000, "repeats": 3, "accuracy_points": 40, "map_points": 11}


def _one_core():
    """Pin to one core for the timings (restored after); a no-op where affinity is unsupported."""
    old = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if old:
        os.sched_setaffinity(0, {min(old)})
    return old


def run(quick: bool = False, laws=None) -> dict:
    from ..laws import Law
    from ..numeric import ROUTE_NAMES, evaluate, prepare
    from ..stability import reference, stability_map
    cfg = QUICK if quick else FULL
    laws = [Law(n) for n in (laws or LAWS)]
    rng = np.random.default_rng(20261213)
    rows = []
    old = _one_core()
    try:
        for law in laws:
            top = min(1e6, law.sigma_max * (1 - 1e-9))
            s = 10 ** rng.uniform(-12, math.log10(top), cfg["n"])
            t0 = time.perf_counter()
            prepare(law)
            row = {"law": law.name, "expression": str(law.f), "prepare_s": time.perf_counter() - t0}
            for method in ("auto", "root"):
                evaluate(law, s[:1000], errors="flag", method=method)
                times = []
                for _ in range(cfg["repeats"]):
                    t0 = time.perf_counter()
                    res = evaluate(law, s, errors="flag", method=method)
                    times.append(time.perf_counter() - t0)
                row[f"{method}_stresses_per_s"] = cfg["n"] / float(np.median(times))
                if method == "auto":
                    routes, counts = np.unique(res.route, return_counts=True)
                    row["routes"] = {ROUTE_NAMES[int(r)]: int(c) for r, c in zip(routes, counts)}
                    row["all_ok"] = bool(np.all(res.success))
            k = cfg["accuracy_points"]
            check = np.unique(np.concatenate([np.logspace(-12, math.log10(top), k // 2),
                                              rng.choice(s, k - k // 2, replace=False)]))
            ref = reference(law, check, 50)
            res = evaluate(law, check, errors="flag", estimate_error=True)
            err = np.abs(res.feff - ref) / ref
            row.update(max_rel_error=float(np.nanmax(err)), worst_sigma=float(check[int(np.nanargmax(err))]),
                       max_error_estimate=float(np.max(res.error_estimate)),
                       estimate_bounds_error=bool(np.all(err <= res.error_estimate)))
            rows.append(row)
        maps = [stability_map(law, sigma=np.logspace(-12, 8, cfg["map_points"]), reference_digits=50,
                              tol=TARGET_ERROR) for law in laws]
    finally:
        if old:
            os.sched_setaffinity(0, old)
    targets = []
    for name, target in TARGETS.items():
        row = next((r for r in rows if r["law"] == name), None)
        if row is not None:
            speed, err = row["auto_stresses_per_s"], row["max_rel_error"]
            targets.append({"law": name, "target_per_s": target, "measured_per_s": speed,
                            "speed_ratio": speed / target, "max_rel_error": err,
                            "met": bool(speed >= target and err <= TARGET_ERROR)})
    return {"config": cfg, "sigma_range": [1e-12, 1e6], "rows": rows, "targets": targets,
            "maps": [_map_dict(m) for m in maps]}


def _map_dict(m) -> dict:
    return {"law": m.law_name, "tol": m.tol, "reference_digits": m.reference_digits, "sigma": m.sigma.tolist(),
            "methods": {k: {"rel_error": [None if not np.isfinite(e) else float(e) for e in v.rel_error],
                            "failure": [int(f) for f in v.failure], "seconds_per_point": v.seconds_per_point,
                            "max_error": v.max_error, "trusted": v.trusted, "note": v.note}
                        for k, v in m.methods.items()}}


def _map_objects(maps: list[dict]) -> list[SimpleNamespace]:
    """The plot functions' view of the maps stored in the results."""
    out = []
    for m in maps:
        methods = {k: SimpleNamespace(rel_error=np.array([np.nan if e is None else e for e in v["rel_error"]]),
                                      failure=np.array(v["failure"]), seconds_per_point=v["seconds_per_point"]
                                      if v["seconds_per_point"] is not None else math.nan)
                   for k, v in m["methods"].items()}
        out.append(SimpleNamespace(law_name=m["law"], sigma=np.array(m["sigma"]), tol=m["tol"],
                                   reference_digits=m["reference_digits"], methods=methods))
    return out


def render(res: dict, out: Path) -> str:
    from ..numeric_cli import plot_speed_accuracy, plot_stability
    cfg = res["config"]
    maps = _map_objects(res["maps"])
    plot_stability(maps, out / "feff_stability.png")
    plot_speed_accuracy(maps, out / "feff_speed_accuracy.png")
    rows = [[r["law"], f"{r['auto_stresses_per_s']:.3g}", f"{r['root_stresses_per_s']:.3g}",
             f"{r['max_rel_error']:.2e}", f"{r['worst_sigma']:.3g}", f"{r['max_error_estimate']:.1e}",
             "yes" if r["estimate_bounds_error"] else "NO", ", ".join(f"{k}: {v:,}" for k, v in r["routes"].items()),
             f"{r['prepare_s']:.2f}"] for r in res["rows"]]
    lines = [
        f"Throughput: {cfg['n']:,} log-uniform stresses in [1e-12, 1e6] (∩ the law's range) per call, median of "
        f"{cfg['repeats']} calls of `evaluate(law, sigma, errors='flag')`, pinned to one core. Accuracy: max relative "
        f"error of F_eff against 50-digit mpmath (`feff_exact`) on {cfg['accuracy_points']} stresses.", "",
        table(rows, ["law", "auto (stresses/s)", "root only (stresses/s)", "max rel. error", "at sigma",
                     "max error estimate", "estimate bounds error", "routes (auto)", "prepare (s)"]),
        "", "## Targets", "",
        table([[v["law"], f"{v['target_per_s']:.0e}", f"{v['measured_per_s']:.3g}", f"{v['speed_ratio']:.2f}×",
                f"{v['max_rel_error']:.2e}", "yes" if v["met"] else "NO"] for v in res["targets"]],
              ["law", "target (stresses/s)", "measured", "ratio", "max rel. error (target 1e-12)", "met"]),
        "", "## Charts", "", "![stability map](feff_stability.png)", "",
        "![speed vs accuracy](feff_speed_accuracy.png)", "",
        f"The map has {cfg['map_points']} stresses from 1e-12 to 1e8; its seconds per point are measured on 20,000 "
        "stresses per call, so they include more per-call overhead than the throughput above.", "",
        "## Where each method is trusted (relative error <= 1e-12 on the map's grid)", ""]
    for m in res["maps"]:
        lines.append(f"**{m['law']}**: " + "; ".join(
            f"{k}: " + (", ".join(f"[{a:.2g}, {b:.2g}]" for a, b in v["trusted"]) or ("n/a" if v["note"] else "nowhere"))
            for k, v in m["methods"].items()))
        lines.append("")
    return "\n".join(lines)


SUITE = Suite("feff", "F_eff benchmark (vectorised float64 evaluator)", run, render,
              "throughput and accuracy of evaluate() per catalog law, stability map, speed vs accuracy")
