"""The ``inference`` suite: the measured-data pipeline on synthetic data with a known answer.

Per law and QPD noise level: wall time of traces -> reference -> calibration -> stress map
(:func:`nsim_theory.inference._coverage.measure_coverage`), the coverage of the stress
intervals and whether the flags agree with where NSIM applies.
"""

from __future__ import annotations

import time
from pathlib import Path

from . import Suite, speed_accuracy_chart, table

__all__ = ["SUITE", "run", "render"]


def run(quick: bool = False) -> dict:
    from ..inference import measure_coverage
    laws = ("exponential", "wlc") if quick else ("exponential", "powerlaw_buckling", "cubic", "wlc")
    opts = (dict(seeds=[0], points=8, synthetic_options={"n_remote": 6}, trace_options={"n_bins": 100})
            if quick else dict(seeds=2, points=16))
    cells = []
    for law in laws:
        t0 = time.perf_counter()
        res = measure_coverage([law], (0.002, 0.005), **opts)
        wall = time.perf_counter() - t0
        for c in res.cells:
            cells.append({"law": law, "noise": c.noise, "seconds_per_run": wall / len(res.runs) if res.runs else None,
                          "wall_s": wall, "applicable": c.n_applicable, "coverage": c.coverage,
                          "flags_agree": c.flags_agree, "a_ratio_max_dev": c.a_ratio_max_dev})
    return {"options": {k: v for k, v in opts.items()}, "cells": cells}


def render(res: dict, out: Path) -> str:
    pts = [{"method": f"noise {c['noise']:g}", "group": c["law"], "seconds": c["seconds_per_run"],
            "error": max(1 - c["coverage"], 1e-3)} for c in res["cells"]]
    speed_accuracy_chart(pts, out / "inference_speed_accuracy.png", title="inference pipeline: time vs miscoverage",
                         xlabel="seconds per synthetic experiment", ylabel="1 - coverage (clipped at 1e-3)",
                         floor=1e-3, target=0.1)
    rows = [[c["law"], c["noise"], f"{c['seconds_per_run']:.2f}", c["applicable"], f"{c['coverage']:.3f}",
             "yes" if c["flags_agree"] else "NO", f"{100 * c['a_ratio_max_dev']:.2f} %"] for c in res["cells"]]
    return "\n".join([f"Options: `{res['options']}` (see `measure_coverage`).", "",
                      table(rows, ["law", "QPD noise", "s per experiment", "applicable points", "coverage",
                                   "flags agree", "max |a/a_exact - 1|"]),
                      "", "![speed vs accuracy](inference_speed_accuracy.png)"])


SUITE = Suite("inference", "Inference pipeline benchmark (synthetic data)", run, render,
              "traces -> reference -> calibration -> stress on synthetic data: time and coverage")
