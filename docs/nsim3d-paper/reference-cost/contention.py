"""Does a second process add throughput to the reference at R = 25.5 on this machine? The same
partial realisation (the first FORCES forces of the reference, as the adaptive run's partial
curves) run alone, then two at once (different seeds) on a 2-process spawn pool; each job's
CPU and the wall of each phase are printed.

    OPENBLAS_NUM_THREADS=1 python docs/nsim3d-paper/reference-cost/contention.py 25.5 15 1004 1005

contention-R25.5.txt is its output (an otherwise idle machine)."""
import argparse
import math
import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor

from lattice.measure import DEFAULT_FORCES
from lattice.nsim import reference_realisation


def job(args):
    radius, forces, seed = args
    t0 = time.perf_counter()
    row = reference_realisation("exponential", radius, 10, seed, forces=DEFAULT_FORCES[:forces], mu=50.0)
    return seed, row["cpu_s"], time.perf_counter() - t0, int(sum(map(math.isfinite, row["k_nl"])))


def main():
    ap = argparse.ArgumentParser(description="one partial reference realisation alone, then two at once")
    ap.add_argument("radius", type=float)
    ap.add_argument("forces", type=int, help=f"how many of the {len(DEFAULT_FORCES)} reference forces to run")
    ap.add_argument("seeds", type=int, nargs=2, help="two network seeds (the first also runs alone)")
    a = ap.parse_args()
    if not (math.isfinite(a.radius) and a.radius > 0) or not 1 <= a.forces <= len(DEFAULT_FORCES):
        ap.error(f"radius must be > 0 and forces in 1..{len(DEFAULT_FORCES)}")
    if min(a.seeds) < 0:
        ap.error("seeds are integers >= 0")
    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        pool.submit(time.sleep, 0).result()                         # both phases pay no start-up
        t0 = time.perf_counter()
        seed, cpu, wall, ok = pool.submit(job, (a.radius, a.forces, a.seeds[0])).result()
        print(f"alone:   seed {seed}: {ok} forces, cpu {cpu:.1f} s, wall {wall:.1f} s "
              f"(phase wall {time.perf_counter() - t0:.1f} s)", flush=True)
        t0 = time.perf_counter()
        rows = list(pool.map(job, [(a.radius, a.forces, s) for s in a.seeds]))
        wall2 = time.perf_counter() - t0
        for seed, cpu2, w, ok in rows:
            print(f"two at once: seed {seed}: {ok} forces, cpu {cpu2:.1f} s, wall {w:.1f} s", flush=True)
    same = [r for r in rows if r[0] == a.seeds[0]][0]
    print(f"phase wall {wall2:.1f} s; seed {a.seeds[0]} CPU {same[1] / cpu:.2f}x alone; "
          f"throughput of two {2 * wall / wall2:.2f}x one")


if __name__ == "__main__":
    main()
