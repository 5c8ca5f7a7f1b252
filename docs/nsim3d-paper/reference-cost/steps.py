"""One reference realisation force by force: path, Newton iterations and CPU seconds per force
(lattice.measure.force_displacement_curve, the SI §2 probe: R, L_f = 10, mu = 50, the central
node along (111), the 22 default forces), each converged state saved to states_R<R>_s<seed>.npz
here (for direct.py).

    python docs/nsim3d-paper/reference-cost/steps.py 25.5 1000 [--cross-check]

old-code-seed1000.txt is the same per-force log (robust_step timed around each force; a trailing
"alt" marks a step whose cross-check ran) taken at commit 672d8a9 with force_displacement_curve's
defaults then -- budget 100 per attempt, cross-check on -- as the reference ran before 63ec7f5."""
import argparse
import pathlib
import time

import numpy as np

import lattice.measure.curves as C
from lattice.network.energy import SpringEnergy
from lattice.network.geometry import fcc_sphere
from lattice.measure import DEFAULT_FORCES
from lattice.network import AXIS_111

here = pathlib.Path(__file__).parent
ap = argparse.ArgumentParser(description="one reference realisation force by force")
ap.add_argument("radius", type=float, help="sphere radius R (> 1)")
ap.add_argument("seed", type=int, help="network seed")
ap.add_argument("--cross-check", action="store_true", help="also ramp from rest after a retry")
args = ap.parse_args()
if not args.radius > 1.0:           # also refuses NaN
    ap.error(f"radius must be a number > 1, got {args.radius}")
R, seed = args.radius, args.seed
net = fcc_sphere(R, fiber_length=10, seed=seed)
energy = SpringEnergy(net, "exponential", mu=50.0)
fixed, x = net.shell, net.positions
node = int(np.argmin(np.where(fixed, np.inf, np.linalg.norm(x, axis=1))))
e = C.unit_directions(x, np.array([node]), AXIS_111)[0]
tracer = C.CurveTracer(energy, x, fixed, node, e, rtol=1e-8, retry=True, cross_check=args.cross_check)
states, total = {}, 0.0
for f in DEFAULT_FORCES:
    c0 = time.process_time()
    tracer.run([f])
    row, cpu = tracer.rows[-1], time.process_time() - c0
    total += cpu
    print(f"F={f:9.3g} {row['path']:9s} cpu={cpu:7.1f}",
          [(a["path"], a["iterations"], a["wall_s"], a["success"], a["message"][:40]) for a in row["attempts"]],
          flush=True)
    states[f"F{f:.4g}"] = np.array(tracer.state)
    np.savez(here / f"states_R{R}_s{seed}.npz", node=node, e=e, **states)
print("nodes", net.n_nodes, "cpu", round(total, 1))
