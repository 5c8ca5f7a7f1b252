"""One probe walked up the first forces of the reference, force by force, by minimize directly:
per force the Newton and CG iterations, the AMG setups and the CPU seconds by part.

    OPENBLAS_NUM_THREADS=1 python docs/nsim3d-paper/reference-cost/handover.py 25.5 1004 15 fresh
    OPENBLAS_NUM_THREADS=1 python docs/nsim3d-paper/reference-cost/handover.py 25.5 1004 15 on-growth

``fresh``: a new AMG hierarchy for every force, refreshed before every Newton solve (the code before
4667424); ``never``: the first force's hierarchy handed on and never refreshed; ``on-growth``: handed
on and refreshed only once CG slows (what the reference does now). handover-*.txt are its outputs
(2026-12-24, 1 BLAS/MKL thread, the machine otherwise idle)."""
import argparse
import math
import time

import numpy as np

from lattice.network.energy import SpringEnergy
from lattice.network.geometry import fcc_sphere
from lattice.measure import DEFAULT_FORCES
from lattice.network import AXIS_111
from lattice.measure import CURVE_MAX_ITER
from lattice.solve.newton import minimize


def main():
    ap = argparse.ArgumentParser(description="a reference probe's first forces, by hierarchy policy")
    ap.add_argument("radius", type=float)
    ap.add_argument("seed", type=int)
    ap.add_argument("forces", type=int, help="how many of the 22 default forces")
    ap.add_argument("policy", choices=["fresh", "never", "on-growth"])
    a = ap.parse_args()
    if not (math.isfinite(a.radius) and a.radius >= 2) or a.seed < 0 or not 1 <= a.forces <= 22:
        ap.error("radius must be >= 2, seed an integer >= 0, forces in 1..22")
    net = fcc_sphere(a.radius, fiber_length=10, seed=a.seed)
    energy = SpringEnergy(net, "exponential", mu=50.0)
    node = int(np.argmin(np.where(net.shell, np.inf, np.linalg.norm(net.positions, axis=1))))
    e = np.asarray(AXIS_111, float) / np.linalg.norm(AXIS_111)
    x = np.array(net.positions)
    state, prec, total = x, None, time.process_time()
    options = {} if a.policy == "fresh" else {"amg_refresh": False if a.policy == "never" else "on-growth"}
    print(f"R = {a.radius:g}, seed {a.seed}, {net.n_nodes} nodes, policy {a.policy}")
    for f in DEFAULT_FORCES[:a.forces]:
        ext = np.zeros_like(x)
        ext[node] = f * e
        c = time.process_time()
        res = minimize(energy, state, net.shell, external=ext, rtol=1e-8, atol=1e-8 * f, max_iter=CURVE_MAX_ITER,
                       preconditioner=prec, **options)
        if options:
            prec = res.preconditioner if res.success else None
        u = float((res.positions[node] - x[node]) @ e)
        parts = " ".join(f"{k} {v:.2f}" for k, v in res.timings.items())
        print(f"F = {f:9.3g}  {'ok' if res.success else 'FAILED'}  newton {res.iterations:3d}  cg {res.cg_iterations:4d}  "
              f"setups {res.amg_setups}  cpu {time.process_time() - c:6.2f} s  u = {u:.10g}  ({parts})", flush=True)
        state = np.array(res.positions)
    print(f"total {time.process_time() - total:.1f} s CPU")


if __name__ == "__main__":
    main()
