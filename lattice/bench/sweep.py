"""The ``sweep`` suite of ``nsim bench``: one sweep of many seeds at each worker count, side by side."""

from __future__ import annotations

import os
import platform
import tempfile
from typing import Any, Mapping, Sequence

import numpy as np

from ..run import run_sweep

__all__ = ["sweep_benchmark", "bench_run", "bench_render"]


def sweep_benchmark(realisations: int = 20, workers: Sequence[int] = (1, 2),
                    scene: str = "lattice.scenes.builders:pinned_sphere",
                    params: Mapping[str, Any] | None = None) -> dict:
    """Wall time of one sweep of ``realisations`` seeds at each worker count, side by side
    (fresh output folders, so every task is computed; pool start-up included)."""
    params = dict(params if params is not None else
                  {"radius": 8.0, "contraction": 0.3, "cell_radius": 2.6, "fiber_length": 6, "probes": 5,
                   "margin": 2.0})
    rows = []
    def load():
        return [round(v, 2) for v in os.getloadavg()] if hasattr(os, "getloadavg") else None

    load_start = load()
    for n in workers:
        with tempfile.TemporaryDirectory(prefix="nsim-sweep-bench-") as tmp:
            res = run_sweep(scene, seeds=range(realisations), params=params, out=tmp, workers=n)
        walls = [t.wall_s for t in res.tasks if t.wall_s is not None]
        rows.append({"workers": n, "threads_per_worker": res.threads_per_worker, "wall_s": round(res.wall_s, 3),
                     "task_median_s": round(float(np.median(walls)), 4) if walls else None,
                     "task_sum_s": round(float(np.sum(walls)), 3), "counts": res.counts,
                     "unconverged": sum(t.success is False for t in res.tasks)})
    base = rows[0]["wall_s"]
    for r in rows:
        r["speedup"] = round(base / r["wall_s"], 2) if r["wall_s"] else None
    return {"suite": "sweep", "scene": scene, "params": params, "realisations": realisations, "rows": rows,
            "cpu_count": os.cpu_count(), "python": platform.python_version(), "load_average_at_start": load_start,
            "load_average_at_end": load()}


def bench_run(quick: bool = False) -> dict:
    """The ``sweep`` suite of ``nsim bench`` (its ``run``): :func:`sweep_benchmark` with 20
    realisations of a pinned sphere R = 8 (quick: 4 of R = 6)."""
    if quick:
        return sweep_benchmark(4, params={"radius": 6.0, "contraction": 0.3, "cell_radius": 1.6, "fiber_length": 4,
                                          "probes": 3, "margin": 1.0})
    return sweep_benchmark()


def bench_render(results: Mapping[str, Any], out: os.PathLike | None = None) -> str:
    """Markdown of :func:`sweep_benchmark`'s results (the suite's ``render``; writes no files)."""
    p = results["params"]
    lines = [f"{results['realisations']} realisations of {results['scene']} "
             f"({', '.join(f'{k}={v}' for k, v in p.items())}), fresh output folders, pool start-up included, "
             f"worker counts run one after the other; {results['cpu_count']} CPUs, load average "
             f"{results['load_average_at_start']} at the start, {results['load_average_at_end']} at the end.", "",
             "| workers | threads each | wall s | task median s | sum of task times s | speed-up |",
             "|---|---|---|---|---|---|"]
    for r in results["rows"]:
        lines.append(f"| {r['workers']} | {r['threads_per_worker']} | {r['wall_s']:.1f} | {r['task_median_s']} | "
                     f"{r['task_sum_s']:.1f} | {r['speedup']} |")
    return "\n".join(lines) + "\n"
