"""Benchmark: this Newton-Krylov minimiser against scipy's L-BFGS-B on the same network and energy.

Used by ``nsim bench``; returns plain dicts (the face writes JSON and Markdown).
"""

from __future__ import annotations

import os
import platform
import time
from typing import Callable

import numpy as np
import scipy
import scipy.optimize

from .boundaries import contracted_ball, fixed_shell, prestrain_111, radial_guess
from .energy import SpringEnergy
from .geometry import fcc_sphere
from .scenes import homogeneous_prestrain, pinned_sphere

__all__ = ["lbfgs_baseline", "run_case", "machine_info", "TARGETS"]

#: (scene, radius) -> wall-time target in seconds from issue 5 (None: only scaling / ratio)
TARGETS = {("homogeneous-prestrain", 25.5): 20.0, ("pinned-sphere", 16.0): 30.0, ("pinned-sphere", 25.5): 300.0}


def machine_info() -> dict:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import pyamg
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "scipy": scipy.__version__, "pyamg": pyamg.__version__,
            "platform": platform.platform(),
            "blas_threads_env": {k: os.environ[k] for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                            "MKL_NUM_THREADS") if k in os.environ},
            "load_average_at_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}


def lbfgs_baseline(energy: SpringEnergy, x0: np.ndarray, fixed: np.ndarray, *, max_seconds: float = 300.0,
                   maxcor: int = 10) -> dict:
    """scipy L-BFGS-B on the free coordinates until its own stall (ftol = gtol = 0) or ``max_seconds``."""
    free = ~fixed
    x = np.array(x0, dtype=float)
    t0 = time.perf_counter()
    calls = {"n": 0}

    def fun(v):
        x[free] = v.reshape(-1, 3)
        ev = energy.evaluate(x)
        calls["n"] += 1
        if not np.isfinite(ev.energy):
            return 1e300, np.zeros_like(v)
        return ev.energy, ev.gradient[free].ravel()

    def cb(intermediate_result):
        if time.perf_counter() - t0 > max_seconds:
            raise StopIteration

    out = scipy.optimize.minimize(fun, x[free].ravel(), jac=True, method="L-BFGS-B", callback=cb,
                                  options={"maxiter": 10 ** 7, "maxfun": 10 ** 7, "ftol": 0.0, "gtol": 0.0,
                                           "maxcor": maxcor})
    wall = time.perf_counter() - t0
    x[free] = out.x.reshape(-1, 3)
    ev = energy.evaluate(x)
    g = ev.gradient[free]
    res = float(np.sqrt(np.max(np.einsum("ij,ij->i", g, g))))
    return {"method": "scipy L-BFGS-B", "wall_s": round(wall, 3), "iterations": int(out.nit),
            "evaluations": calls["n"], "max_residual": res, "max_bond_force": ev.max_bond_force,
            "relative_residual": res / ev.max_bond_force, "message": str(out.message),
            "stopped_by_time": wall > max_seconds}


def run_case(scene: str, radius: float, *, contraction: float = 0.55, strain: float = 0.1, mu: float = 50.0,
             fiber_length: int | None = None, seed: int = 0, baseline: bool = True,
             baseline_max_seconds: float = 300.0, progress: Callable[[str], None] | None = None) -> dict:
    """Time one scene at one radius with both minimisers (probes off: minimisation only)."""
    if scene == "homogeneous-prestrain":
        lf = 10 if fiber_length is None else fiber_length
        net = fcc_sphere(radius, fiber_length=lf, seed=seed)
        ours = homogeneous_prestrain(radius, strain, mu=mu, fiber_length=lf, seed=seed, probes=0, network=net)
        energy = SpringEnergy(net, "exponential", mu=mu)
        bnd = fixed_shell(net, prestrain_111(strain))
        x0, fixed = bnd.positions, bnd.fixed
        params = {"strain": strain, "mu": mu, "fiber_length": lf}
    elif scene == "pinned-sphere":
        lf = 22 if fiber_length is None else fiber_length
        net = fcc_sphere(radius, fiber_length=lf, seed=seed)
        ours = pinned_sphere(radius, contraction, mu=mu, fiber_length=lf, seed=seed, probes=0, network=net)
        energy = SpringEnergy(net, "exponential", mu=mu)
        bnd = contracted_ball(net, 5.1, contraction)
        x0, fixed = radial_guess(net, 5.1, contraction), bnd.fixed
        params = {"contraction": contraction, "mu": mu, "fiber_length": lf, "cell_radius": 5.1}
    else:
        raise ValueError(f"unknown scene {scene!r}")
    s = ours.summary()
    row = {"scene": scene, "radius": radius, "nodes": net.n_nodes, "bonds": net.n_bonds,
           "free_nodes": int((~fixed).sum()), "params": params,
           "newton": {"wall_s": s["wall_s"], "minimize_s": ours.timings.get("minimize_s"),
                      "iterations": s["iterations"], "cg_iterations": s["cg_iterations"],
                      "max_residual": s["max_residual"], "max_bond_force": s["max_bond_force"],
                      "relative_residual": s["relative_residual"], "success": s["success"],
                      "message": s["message"], "load_steps": s.get("load_steps"),
                      "solver_timings": s["solver_timings"]}}
    if progress:
        progress(f"{scene} R={radius}: newton {s['wall_s']:.1f} s, rel. residual {s['relative_residual']:.1e}")
    if baseline:
        b = lbfgs_baseline(energy, x0, fixed, max_seconds=baseline_max_seconds)
        row["lbfgs"] = b
        row["ratio_lbfgs_over_newton"] = round(b["wall_s"] / max(row["newton"]["minimize_s"] or s["wall_s"], 1e-9), 2)
        if progress:
            progress(f"{scene} R={radius}: L-BFGS-B {b['wall_s']:.1f} s, rel. residual {b['relative_residual']:.1e}")
    target = TARGETS.get((scene, float(radius)))
    if target is not None:
        t = row["newton"]["minimize_s"]
        row["target_s"] = target
        row["target_met"] = bool(s["success"] and t <= target and s["relative_residual"] <= 1e-8 * 1.0001)
        row["target_excess"] = round(t / target, 2)
    return row
