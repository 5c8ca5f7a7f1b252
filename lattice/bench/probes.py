"""Benchmarks of the probes, self-contained so ``nsim bench`` can register them.

* :func:`probes_suite`: ``linear_stiffness`` at many probes of the pinned sphere's equilibrium,
  one AMG-CG solve per probe against one direct factorisation with all right-hand sides,
  side by side in one run (same equilibrium, same probes).
* :func:`curve_suite`: the unstressed reference curve (shell fixed, probe at the free node nearest
  the centre, along (111), default forces) with retries: how many forces converge, by which path,
  whether k_nl increases, the wall and CPU time, the peak memory.

Both return plain dicts (machine and load included); library code, nothing printed.
"""

from __future__ import annotations

import os
import platform
import time
from typing import Callable

import numpy as np

from .._lib.memory import peak_memory_mb
from ..measure import force_displacement_curve, linear_stiffness
from ..network import AXIS_111, SpringEnergy, contracted_ball, fcc_sphere
from ..scenes import pinned_sphere
from ..solve import backends

__all__ = ["probes_suite", "curve_suite", "center_probe"]


def _machine() -> dict:
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "blas_threads_env": {k: os.environ[k] for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                            "MKL_NUM_THREADS") if k in os.environ}}


def _load() -> list[float] | None:
    return [round(v, 2) for v in os.getloadavg()] if hasattr(os, "getloadavg") else None


def center_probe(network, direction=AXIS_111) -> int:
    """The free node nearest the centre along ``direction``: the smallest distance from the
    origin among free nodes, ties broken by the largest projection on ``direction``."""
    free = ~network.shell
    r = np.linalg.norm(network.positions, axis=1)
    cand = np.nonzero(free & (r <= r[free].min() + 1e-9))[0]
    return int(cand[np.argmax(network.positions[cand] @ np.asarray(direction, float))])


def curve_suite(radii=(16.0, 25.5), *, mu: float = 50.0, fiber_length: int = 22, seed: int = 0,
                forces=None, cross_check: bool | str = True,
                progress: Callable[[str], None] | None = None) -> dict:
    """The unstressed reference curve at each radius, with retries: how far up the forces it gets.

    ``cross_check`` as for :func:`~lattice.measure.force_displacement_curve` (``"all"`` also
    ramps every force from rest, to find where two paths reach different minima; it costs
    about one more minimisation per force, so its times are not those of the plain curve).
    """

    rows = []
    for radius in radii:
        net = fcc_sphere(radius, fiber_length=fiber_length, seed=seed)
        energy = SpringEnergy(net, "exponential", mu=mu)
        node = center_probe(net)
        load0 = _load()
        t0, c0 = time.perf_counter(), time.process_time()
        curve = force_displacement_curve(energy, net.positions, net.shell, node, AXIS_111, forces=forces,
                                         cross_check=cross_check)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        k = curve.k_nl[curve.k_nl_valid]
        row = {"radius": radius, "nodes": net.n_nodes, "free_dof": 3 * int((~net.shell).sum()), "node": node,
               "forces": len(curve.forces), "converged": int(curve.success.sum()),
               "valid": int(curve.k_nl_valid.sum()), "k_nl_increasing": bool(np.all(np.diff(k) > 0)),
               "k_min": float(k.min()) if k.size else None, "k_max": float(k.max()) if k.size else None,
               "paths": {p: curve.path.count(p) for p in sorted(set(curve.path))},
               "path_dependent": int(np.sum(curve.path_dependent)), "cross_check": cross_check,
               "wall_s": round(wall, 2), "cpu_s": round(cpu, 2), "peak_memory_mb": peak_memory_mb(),
               "load_before": load0, "load_after": _load(), "curve": curve.summary(),
               "iterations": [int(v) for v in curve.iterations]}
        rows.append(row)
        if progress:
            progress(f"curve R={radius}: {row['converged']}/{row['forces']} converged, paths {row['paths']}, "
                     f"k_nl {row['k_min']:.4g}..{row['k_max']:.4g}, {wall:.1f} s wall, {cpu:.1f} s CPU")
    return {"suite": "probe-curves", "machine": _machine(), "rows": rows}


def probes_suite(radii=(16.0, 25.5), *, probes: int = 352, amg_probes: int | None = None,
                 contraction: float = 0.55, mu: float = 50.0, fiber_length: int = 22, seed: int = 0,
                 progress: Callable[[str], None] | None = None) -> dict:
    """``linear_stiffness`` at ``probes`` nodes of the pinned sphere's equilibrium, direct vs AMG-CG.

    Per radius: the scene (minimisation, then its probes through the default method), the same
    probes again by ``method="direct"`` and by ``method="amg"`` (the first ``amg_probes`` of
    them, default all: AMG-CG costs seconds per probe, so a subset gives its per-probe time and
    the extrapolation to all probes is labelled as such), the largest relative difference of
    their k, and the ratios. Timings in seconds (wall, and the process's CPU time, which a shared
    machine's load distorts less), the load average before and after each part.
    """

    rows = []
    for radius in radii:
        net = fcc_sphere(radius, fiber_length=fiber_length, seed=seed)
        row: dict = {"radius": radius, "nodes": net.n_nodes, "probes": probes, "load_start": _load()}
        c0 = time.process_time()
        scene = pinned_sphere(radius, contraction, mu=mu, fiber_length=fiber_length, seed=seed, probes=probes,
                              network=net)
        row["scene_cpu_s"] = round(time.process_time() - c0, 2)     # minimisation + the scene's probes
        row.update({"success": scene.success, "minimize_s": scene.timings.get("minimize_s"),
                    "scene_probes_s": scene.timings.get("probes_s"),
                    "relative_residual": scene.summary()["relative_residual"]})
        energy = SpringEnergy(net, "exponential", mu=mu)
        fixed = contracted_ball(net, 5.1, contraction).fixed
        nodes, dirs = scene.probe_nodes, scene.probe_directions
        row["free_dof"] = 3 * int((~fixed).sum())
        if len(nodes) == 0 or not scene.success:
            row["note"] = "no probe nodes between the cell and the shell" if scene.success else "not minimised"
            rows.append(row)
            continue
        if progress:
            progress(f"probes R={radius}: minimised in {row['minimize_s']} s, scene probes {row['scene_probes_s']} s")
        if "pardiso" in backends() or row["free_dof"] <= 6000:
            c0 = time.process_time()
            d = linear_stiffness(energy, scene.positions, fixed, nodes, dirs, method="direct")
            row["direct"] = {"method": d.method, "wall_s": round(d.wall_s, 3), "timings": d.timings,
                             "cpu_s": round(time.process_time() - c0, 2), "load_after": _load()}
            if progress:
                progress(f"probes R={radius}: direct ({d.method}) {d.wall_s:.1f} s {d.timings}")
        m = len(nodes) if amg_probes is None else min(int(amg_probes), len(nodes))
        c0 = time.process_time()
        a = linear_stiffness(energy, scene.positions, fixed, nodes[:m], dirs[:m], method="amg")
        cpu = time.process_time() - c0
        per = a.wall_s / max(m, 1)
        row["amg"] = {"probes": m, "wall_s": round(a.wall_s, 3), "per_probe_s": round(per, 4),
                      "all_probes_s": round(per * len(nodes), 2), "extrapolated": m < len(nodes),
                      "cg_iterations": a.cg_iterations, "timings": a.timings, "cpu_s": round(cpu, 2),
                      "all_probes_cpu_s": round(cpu / max(m, 1) * len(nodes), 2), "load_after": _load()}
        if progress:
            progress(f"probes R={radius}: AMG-CG {m} probes {a.wall_s:.1f} s ({per:.2f} s per probe)")
        if "direct" in row:
            row["max_rel_diff"] = float(np.max(np.abs(d.k[:m] / a.k - 1)))
            row["amg_over_direct"] = round(row["amg"]["all_probes_s"] / max(d.wall_s, 1e-9), 1)
            row["direct_over_minimize"] = round(d.wall_s / max(row["minimize_s"] or 1e-9, 1e-9), 2)
        rows.append(row)
    return {"suite": "probes", "machine": _machine(), "rows": rows}
