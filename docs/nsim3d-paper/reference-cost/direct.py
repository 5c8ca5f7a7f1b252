"""One direct minimisation between two forces of steps.py's saved states, with a given Newton
budget and a per-iteration log (energy, residual, Hessian used, CG iterations, trust radius).

    python docs/nsim3d-paper/reference-cost/direct.py 25.5 1000 4642 10000 400

direct-400-F1e4.txt and direct-400-F1e5.txt are its logs from 4.64e3 to 1e4 and from 4.64e4
to 1e5 (budget 400)."""
import pathlib
import sys
import time

import numpy as np

from lattice.energy import SpringEnergy
from lattice.geometry import fcc_sphere
from lattice.solver import minimize

here = pathlib.Path(__file__).parent
R, seed, f0, f1, budget = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3], float(sys.argv[4]), int(sys.argv[5])
saved = np.load(here / f"states_R{R}_s{seed}.npz")
net = fcc_sphere(R, fiber_length=10, seed=seed)
energy = SpringEnergy(net, "exponential", mu=50.0)
node, e, x = int(saved["node"]), saved["e"], saved[f"F{f0}"]
ext = np.zeros_like(x)
ext[node] = f1 * e


def log(info):
    print(f"  it={info.iteration} E={info.energy:.6f} res={info.max_residual:.3e} tol={info.tolerance:.1e} "
          f"{info.hessian} cg={info.cg_iterations} r={info.trust_radius:.3g} {info.cg_status} "
          f"t={info.elapsed_s:.1f}", flush=True)


c0 = time.process_time()
res = minimize(energy, x, net.shell, external=ext, rtol=1e-8, atol=1e-8 * f1, max_iter=budget, callback=log)
print(res, "cpu", time.process_time() - c0, "u", (res.positions[node] - net.positions[node]) @ e, "E", res.energy)
