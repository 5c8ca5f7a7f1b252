"""The remote reference's k0 (one probe at rest, at the free node nearest the centre, along
(111)) by each linear_stiffness method, with its CPU time and the solver's own timings.

    OPENBLAS_NUM_THREADS=1 python docs/nsim3d-paper/reference-cost/k0.py 25.5 1004 amg direct

k0-R25.5.txt and k0-R12.txt are its output (2026-12-24, OPENBLAS_NUM_THREADS=MKL_NUM_THREADS=1, idle)."""
import argparse
import math
import time

import numpy as np

from lattice.network.energy import SpringEnergy
from lattice.network.geometry import fcc_sphere
from lattice.network import AXIS_111
from lattice.measure import linear_stiffness


def main():
    ap = argparse.ArgumentParser(description="k0 of one reference realisation by each method")
    ap.add_argument("radius", type=float)
    ap.add_argument("seed", type=int)
    ap.add_argument("methods", nargs="+", choices=["amg", "direct", "auto"])
    a = ap.parse_args()
    if not (math.isfinite(a.radius) and a.radius >= 2) or a.seed < 0:
        ap.error("radius must be >= 2 and seed an integer >= 0")
    net = fcc_sphere(a.radius, fiber_length=10, seed=a.seed)
    energy = SpringEnergy(net, "exponential", mu=50.0)
    r = np.where(net.shell, np.inf, np.linalg.norm(net.positions, axis=1))
    node = int(np.argmin(r))
    print(f"R = {a.radius:g}, seed {a.seed}: {3 * int((~net.shell).sum())} unknowns, probe node {node}")
    for method in a.methods:
        c0 = time.process_time()
        k = linear_stiffness(energy, net.positions, net.shell, [node], AXIS_111, method=method)
        print(f"{method:6s} k0 = {k.k[0]:.15g}  {k.method}, {k.cg_iterations} CG iterations, "
              f"cpu {time.process_time() - c0:.2f} s, {k.timings}", flush=True)


if __name__ == "__main__":
    main()
