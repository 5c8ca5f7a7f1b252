"""The lattice package's benchmark suites of ``nsim bench``: ``lattice``, ``scenes``, ``probes``.

* ``lattice`` — this Newton-Krylov minimiser against scipy's L-BFGS-B on the same network
  and energy (:func:`run_case`), both scenes over radii;
* ``scenes`` — the paper's three scenes end to end (build, minimise, probe);
* ``probes`` — k_lin by one sparse LU (direct) against AMG-preconditioned CG at several
  tolerances, on one prestrained equilibrium;
* ``sweep`` — realisations through the process pool, 1 worker against 2 (:mod:`lattice.run.sweep`).

Registered in the ``nsim.bench_suites`` entry-point group; results are plain dicts.
"""

from __future__ import annotations

import os
import platform
import time
from typing import Callable

import numpy as np
import scipy
import scipy.optimize

from .._lib.memory import freed_memory_kept, keep_freed_memory, peak_memory_mb
from ..measure import directions_to_center, linear_stiffness
from ..network import SpringEnergy, contracted_ball, fcc_sphere, fixed_shell, prestrain_111, radial_guess
from ..scenes import ellipsoid_cell, homogeneous_prestrain, pinned_sphere
from ..solve import minimize
from .sweep import bench_render, bench_run

__all__ = ["lbfgs_baseline", "run_case", "machine_info", "TARGETS", "LATTICE", "SCENES", "PROBES", "SWEEP"]

#: (scene, radius) -> the wall-time target in seconds the lattice is designed to meet
#: (docs/benchmarks/lattice.md); R = 55 is about 10^6 nodes
TARGETS = {("homogeneous-prestrain", 25.5): 20.0, ("pinned-sphere", 16.0): 30.0, ("pinned-sphere", 25.5): 300.0,
           ("pinned-sphere", 55.0): 900.0}

#: beyond the paper's size: pinned sphere only, Newton only (L-BFGS-B is hopeless there),
#: not in ``--quick``; each case also with linear springs of the same k0
LARGE_RADII = (40.0, 55.0)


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


def _cell_radius(radius: float) -> float:
    """The paper's cell (5.1) where it fits the sphere (R >= 12); below, the paper's ratio a/R = 0.2
    (a 5.1 cell in R = 8 or 10 stretches bonds past half their length: lattice.scenes.checks refuses it)."""
    return 5.1 if radius >= 12 else round(0.2 * radius, 2)


def run_case(scene: str, radius: float, *, contraction: float = 0.55, strain: float = 0.1, mu: float = 50.0,
             fiber_length: int | None = None, seed: int = 0, baseline: bool = True,
             baseline_max_seconds: float = 300.0, law: str | None = None,
             progress: Callable[[str], None] | None = None) -> dict:
    """Time one scene at one radius with both minimisers (probes off: minimisation only);
    ``law`` replaces exp(mu x) - 1 (pinned sphere only, e.g. the linear control ``"50*x"``).
    Records the minimisation's wall time, the CPU time of build + minimisation and the process's
    peak RSS after it."""
    if law is not None and scene != "pinned-sphere":
        raise ValueError("law= applies to the pinned sphere only")
    cpu0 = _cpu_s()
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
        energy = SpringEnergy(net, law) if law is not None else SpringEnergy(net, "exponential", mu=mu)
        cell = _cell_radius(radius)
        ours = pinned_sphere(radius, contraction, mu=mu, fiber_length=lf, seed=seed, probes=0, network=net,
                             law=law, cell_radius=cell)
        bnd = contracted_ball(net, cell, contraction)
        x0, fixed = radial_guess(net, cell, contraction), bnd.fixed
        params = {"contraction": contraction, "mu": mu, "fiber_length": lf, "cell_radius": cell}
        if law is not None:
            params = {"contraction": contraction, "law": law, "fiber_length": lf, "cell_radius": cell}
    else:
        raise ValueError(f"unknown scene {scene!r}")
    cpu = _cpu_s() - cpu0
    s = ours.summary()
    row = {"scene": scene, "radius": radius, "nodes": net.n_nodes, "bonds": net.n_bonds,
           "free_nodes": int((~fixed).sum()), "params": params,
           "newton": {"wall_s": s["wall_s"], "minimize_s": ours.timings.get("minimize_s"),
                      "iterations": s["iterations"], "cg_iterations": s["cg_iterations"],
                      "max_residual": s["max_residual"], "max_bond_force": s["max_bond_force"],
                      "relative_residual": s["relative_residual"], "success": s["success"],
                      "message": s["message"], "load_steps": s.get("load_steps"),
                      "solver_timings": s["solver_timings"], "cpu_s": round(cpu, 1),
                      "peak_rss_mb": peak_memory_mb()}}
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


def _cpu_s() -> float:
    import resource
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


# ----------------------------------------------------------------------------- suites
def _suite_tools():
    from nsim_theory.bench import Suite, speed_accuracy_chart, table
    return Suite, speed_accuracy_chart, table


def malloc_policy() -> str:
    """Keep freed memory for reuse in this process (:func:`lattice._lib.memory.keep_freed_memory`, the
    default of ``nsim scene run``/``sweep``) unless ``NSIM_KEEP_FREED_MEMORY=0``; returns the
    setting, for the record (``nsim bench`` has no per-suite flags)."""
    if os.environ.get("NSIM_KEEP_FREED_MEMORY", "1").strip().lower() in ("0", "no", "false", "off"):
        return "default (NSIM_KEEP_FREED_MEMORY=0)"
    return "heap, freed memory kept" if (freed_memory_kept() or keep_freed_memory()) else "default (no glibc)"


def run_lattice(quick: bool = False) -> dict:
    """Both scenes over radii, Newton and L-BFGS-B (quick: R = 6, 8 / 8, 10, L-BFGS-B capped at 60 s);
    the full run adds the pinned sphere at :data:`LARGE_RADII` (Newton only, exponential and linear
    springs; R = 55 is about 10^6 nodes, 8 GB and tens of minutes on 2 cores). Freed memory is
    kept for reuse (:func:`malloc_policy`)."""
    malloc = malloc_policy()
    radii = {"homogeneous-prestrain": [6.0, 8.0], "pinned-sphere": [8.0, 10.0]} if quick else \
        {s: [8.0, 12.0, 16.0, 25.5] for s in ("homogeneous-prestrain", "pinned-sphere")}
    cases = [run_case(scene, r, baseline=True, baseline_max_seconds=60.0 if quick else 300.0)
             for scene, rs in radii.items() for r in rs]
    if not quick:
        cases += [run_case("pinned-sphere", r, baseline=False, law=law) for r in LARGE_RADII
                  for law in (None, "50*x")]
    scaling = {}
    for scene in sorted({c["scene"] for c in cases}):
        rows = [c for c in cases if c["scene"] == scene and c["newton"]["success"] and "law" not in c["params"]]
        if len(rows) >= 2:
            n = np.log([c["free_nodes"] for c in rows])
            t = np.log([c["newton"]["minimize_s"] for c in rows])
            scaling[scene] = round(float(np.polyfit(n, t, 1)[0]), 2)
    return {"radii": radii, "cases": cases, "scaling": scaling, "malloc": malloc}


def render_lattice(res: dict, out) -> str:
    _, chart, table = _suite_tools()
    pts = []
    for c in res["cases"]:
        g = f"{c['scene']} R={c['radius']:g}" + (f" {c['params']['law']}" if "law" in c["params"] else "")
        pts.append({"method": "Newton-Krylov (AMG-CG)", "group": g, "seconds": c["newton"]["minimize_s"],
                    "error": c["newton"]["relative_residual"]})
        if "lbfgs" in c:
            pts.append({"method": "scipy L-BFGS-B", "group": g, "seconds": c["lbfgs"]["wall_s"],
                        "error": c["lbfgs"]["relative_residual"]})
    chart(pts, out / "lattice_speed_accuracy.png", title="lattice minimisers: time vs residual reached",
          xlabel="seconds (minimisation)", ylabel="relative residual (max free-node force / max bond force)",
          target=1e-8)
    rows = []
    for c in res["cases"]:
        nw, lb = c["newton"], c.get("lbfgs")
        tgt = ""
        if "target_s" in c:
            tgt = f"< {c['target_s']:g} s: {'met' if c['target_met'] else 'MISSED x' + str(c['target_excess'])}"
        peak = nw.get("peak_rss_mb")
        rows.append([c["scene"] + (f" ({c['params']['law']})" if "law" in c["params"] else ""), f"{c['radius']:g}",
                     c["free_nodes"], f"{nw['minimize_s']:.1f}", nw.get("cpu_s", "-"),
                     "-" if peak is None else f"{peak / 1024:.1f}",
                     f"{nw['iterations']} ({nw['cg_iterations']})",
                     f"{nw['relative_residual']:.1e}{'' if nw['success'] else ' FAILED'}",
                     f"{lb['wall_s']:.1f}" if lb else "-", lb["iterations"] if lb else "-",
                     (f"{lb['relative_residual']:.1e}" + (" (time cap)" if lb.get("stopped_by_time") else ""))
                     if lb else "-", c.get("ratio_lbfgs_over_newton", "-"), tgt])
    lines = ["Residual = largest force norm on a free node, relative = residual / largest bond force. Newton time "
             "is the minimisation alone (network built once, shared by both methods); L-BFGS-B runs with "
             "ftol = gtol = 0 until it stalls or hits its time cap. malloc: "
             f"{res.get('malloc', 'default')} (`NSIM_KEEP_FREED_MEMORY=0` for glibc's default).", "",
             table(rows, ["scene", "R", "free nodes", "Newton s", "CPU s", "peak RSS GB", "its (CG)", "rel. residual",
                          "L-BFGS-B s", "its",
                          "rel. residual", "ratio", "target"])]
    if res["scaling"]:
        lines += ["", "Fitted exponent of Newton wall time against free nodes (target <= 1.3): "
                  + ", ".join(f"{k}: N^{v}" for k, v in res["scaling"].items())]
    lines += ["", "![speed vs accuracy](lattice_speed_accuracy.png)"]
    return "\n".join(lines)


def run_scenes(quick: bool = False) -> dict:
    """The three scenes end to end (quick: small radii, few probes)."""
    if quick:
        jobs = [("homogeneous-prestrain", lambda: homogeneous_prestrain(8.0, probes=4, margin=2.0)),
                ("pinned-sphere", lambda: pinned_sphere(9.0, cell_radius=1.8, probes=4, margin=1.5)),
                ("ellipsoid-cell", lambda: ellipsoid_cell(10.0, semi_axes=(3.6, 1.2, 1.2), probes=2, margin=1.5))]
    else:
        jobs = [("homogeneous-prestrain", lambda: homogeneous_prestrain()),
                ("pinned-sphere", lambda: pinned_sphere()),
                ("ellipsoid-cell", lambda: ellipsoid_cell())]
    rows = []
    for name, job in jobs:
        s = job().summary()
        rows.append({"scene": name, "nodes": s["nodes"], "bonds": s["bonds"], "wall_s": s["wall_s"],
                     "success": s["success"], "iterations": s["iterations"],
                     "relative_residual": s["relative_residual"], "probes": s["probes"],
                     "k_lin_median": (s.get("k_lin") or {}).get("median"), "params": s["params"],
                     "timings": s["timings"]})
    return {"scenes": rows}


def render_scenes(res: dict, out) -> str:
    _, chart, table = _suite_tools()
    chart([{"method": r["scene"], "group": f"{r['nodes']} nodes", "seconds": r["wall_s"],
            "error": r["relative_residual"]} for r in res["scenes"]], out / "scenes_speed_accuracy.png",
          title="scenes end to end: time vs residual", xlabel="seconds (build + minimise + probe)",
          ylabel="relative residual", target=1e-8)
    rows = [[r["scene"], r["nodes"], r["bonds"], f"{r['wall_s']:.1f}", r["iterations"],
             f"{r['relative_residual']:.1e}", "yes" if r["success"] else "NO", r["probes"],
             "-" if r["k_lin_median"] is None else f"{r['k_lin_median']:.4g}"] for r in res["scenes"]]
    return "\n".join([table(rows, ["scene", "nodes", "bonds", "wall s", "iterations", "rel. residual", "success",
                                   "probes", "k_lin median"]), "", "![speed vs accuracy](scenes_speed_accuracy.png)"])


def run_probes(quick: bool = False) -> dict:
    """k_lin at the same nodes: direct LU (the reference) and AMG-CG at rtol 1e-6 / 1e-8 / 1e-10."""
    radius = 8.0 if quick else 16.0
    net = fcc_sphere(radius, fiber_length=10, seed=0)
    energy = SpringEnergy(net, "exponential", mu=50.0)
    bnd = fixed_shell(net, prestrain_111(0.05))
    eq = minimize(energy, bnd.positions, bnd.fixed)
    free = np.flatnonzero(~bnd.fixed)
    rng = np.random.default_rng(0)
    nodes = np.sort(rng.choice(free, 8 if quick else 16, replace=False))
    dirs = directions_to_center(eq.positions, nodes)
    t0 = time.perf_counter()
    direct = linear_stiffness(energy, eq.positions, bnd.fixed, nodes, dirs, method="direct")
    rows = [{"method": "direct (sparse LU)", "seconds_per_probe": (time.perf_counter() - t0) / len(nodes),
             "max_rel_error": 0.0, "cg_iterations": 0}]
    for rtol in (1e-6, 1e-8, 1e-10):
        t0 = time.perf_counter()
        amg = linear_stiffness(energy, eq.positions, bnd.fixed, nodes, dirs, method="amg", rtol=rtol)
        rows.append({"method": f"AMG-CG rtol {rtol:g}", "seconds_per_probe": (time.perf_counter() - t0) / len(nodes),
                     "max_rel_error": float(np.max(np.abs(amg.k - direct.k) / direct.k)),
                     "cg_iterations": amg.cg_iterations})
    return {"radius": radius, "free_nodes": int(len(free)), "probes": int(len(nodes)),
            "equilibrium_relative_residual": eq.relative_residual, "rows": rows}


def render_probes(res: dict, out) -> str:
    _, chart, table = _suite_tools()
    chart([{"method": r["method"], "group": f"R={res['radius']:g}", "seconds": r["seconds_per_probe"],
            "error": r["max_rel_error"]} for r in res["rows"]], out / "probes_speed_accuracy.png",
          title="k_lin probes: time vs agreement with the direct solve", xlabel="seconds per probe",
          ylabel="max relative difference from direct LU (direct: clipped)")
    rows = [[r["method"], f"{r['seconds_per_probe']:.3g}", f"{r['max_rel_error']:.1e}", r["cg_iterations"]]
            for r in res["rows"]]
    return "\n".join([f"{res['probes']} probes on a prestrained sphere (R = {res['radius']:g}, "
                      f"{res['free_nodes']} free nodes, exp(50x) - 1, equilibrium relative residual "
                      f"{res['equilibrium_relative_residual']:.1e}); direct is the reference.", "",
                      table(rows, ["method", "s per probe", "max rel. difference", "CG iterations (total)"]),
                      "", "![speed vs accuracy](probes_speed_accuracy.png)"])


def run_sweep(quick: bool = False) -> dict:
    """The ``sweep`` suite: :func:`lattice.bench.sweep.bench_run` (1 worker against 2)."""
    return bench_run(quick)


def render_sweep(res: dict, out) -> str:
    return bench_render(res, out)


def _make_suites():
    Suite = _suite_tools()[0]
    return (Suite("sweep", "Scene sweeps: 1 worker against 2", run_sweep, render_sweep,
                  "realisations of a pinned sphere through the process pool, by worker count"),
            Suite("lattice", "Lattice minimiser benchmark", run_lattice, render_lattice,
                  "Newton-Krylov vs scipy L-BFGS-B on both scenes over radii"),
            Suite("scenes", "Scenes end to end", run_scenes, render_scenes,
                  "homogeneous prestrain, pinned sphere, ellipsoid cell: build, minimise, probe"),
            Suite("probes", "k_lin probes: direct vs AMG-CG", run_probes, render_probes,
                  "one LU for all probes against AMG-CG at several tolerances"))


SWEEP, LATTICE, SCENES, PROBES = _make_suites()
