"""One direct minimisation between two forces of steps.py's saved states, with a given Newton
budget and a per-iteration log (energy, residual, Hessian used, CG iterations, trust radius).

    python docs/nsim3d-paper/reference-cost/direct.py 25.5 1000 4642 10000 400

direct-400-F1e4.txt and direct-400-F1e5.txt are its logs from 4.64e3 to 1e4 and from 4.64e4
to 1e5 (budget 400)."""
import argparse
import math
import pathlib
import time

import numpy as np

from lattice.network.energy import SpringEnergy
from lattice.network.geometry import fcc_sphere
from lattice.solve.newton import minimize

here = pathlib.Path(__file__).parent
ap = argparse.ArgumentParser(description="one direct minimisation from a state saved by steps.py")
ap.add_argument("radius", type=float)
ap.add_argument("seed", type=int)
ap.add_argument("start", help="the saved force to start from, as steps.py names it (e.g. 4642)")
ap.add_argument("force", type=float, help="the force to reach (> 0)")
ap.add_argument("budget", type=int, help="Newton iterations allowed (>= 1)")
args = ap.parse_args()
if not (math.isfinite(args.force) and args.force > 0) or args.budget < 1:
    ap.error("force must be a finite number > 0 and budget an integer >= 1")
R, seed, f0, f1, budget = args.radius, args.seed, args.start, args.force, args.budget
path = here / f"states_R{R}_s{seed}.npz"
if not path.exists():
    ap.error(f"{path.name} not found: run steps.py {R:g} {seed} first")
saved = np.load(path)
if f"F{f0}" not in saved:
    ap.error(f"no saved state F{f0}; saved: {', '.join(k for k in saved.files if k.startswith('F'))}")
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
