"""The isotropic macro box's CPU time and its stress curve, to compare two versions of the code:

    OPENBLAS_NUM_THREADS=1 python docs/nsim3d-paper/reference-cost/macro_cost.py 24
    OPENBLAS_NUM_THREADS=1 PYTHONPATH=/path/to/older/checkout python .../macro_cost.py 24

macro-n24-*.txt are its outputs (2026-12-24, 1 BLAS/MKL thread, idle): 4667424 (one AMG hierarchy
handed from strain to strain) against 7eca655 (a new one per strain)."""
import argparse
import time

import lattice
from lattice.nsim import macro_rheology


def main():
    ap = argparse.ArgumentParser(description="CPU time and stress of the isotropic macro box")
    ap.add_argument("n", type=int, help="cubic cells per side (the paper: 40)")
    a = ap.parse_args()
    if a.n < 2:
        ap.error("n must be >= 2")
    c = time.process_time()
    m = macro_rheology("exponential", a.n, "isotropic", mu=50.0)
    print(f"code: {lattice.__file__}")
    print(f"n = {a.n}: {m.nodes} nodes, {int(m.converged.sum())} of {len(m.strains)} strains relaxed, "
          f"{time.process_time() - c:.1f} s CPU")
    for g, s in zip(m.strains, m.stress):
        print(f"gamma {g:.6g}  sigma {float(s)!r}")


if __name__ == "__main__":
    main()
