"""How far the probe's nonlinear zone reaches in the remote reference, force by force: one
realisation (seed 1000, exponential mu = 50, L_f = 10, the reference's own construction: the free
node nearest the centre pushed along (111), shell clamped), the bonds stiffened (or softened) by
1.1x, 2x and 10x k0 located by lattice.measure.nonlinear_zone after each force.

    python docs/nsim3d-paper/finite-size/zone.py 12 16 20.5 25.5:1000   # R[:largest force]

writes zone-R<R>.json here (per force: displacement, CPU seconds, the zone's radii at quantiles
0.5, 0.9, 0.99, 1 and whether it reaches the shell)."""
import json
import pathlib
import sys
import time

import numpy as np

from lattice.measure import DEFAULT_FORCES, CurveTracer, nonlinear_zone
from lattice.network import AXIS_111, SpringEnergy, fcc_sphere

here = pathlib.Path(__file__).parent
LEVELS = (1.1, 2.0, 10.0)
for arg in sys.argv[1:]:
    radius, _, top = arg.partition(":")
    radius, top = float(radius), float(top or 1e5)
    net = fcc_sphere(radius, fiber_length=10, seed=1000)
    energy = SpringEnergy(net, "exponential", mu=50.0)
    r = np.where(net.shell, np.inf, np.linalg.norm(net.positions, axis=1))
    node = int(np.argmin(r))
    tracer = CurveTracer(energy, net.positions, net.shell, node, AXIS_111, rtol=1e-8, retry=True, cross_check=False)
    rows = []
    for f in DEFAULT_FORCES[DEFAULT_FORCES <= top * (1 + 1e-9)]:
        c0 = time.process_time()
        tracer.run([float(f)])
        step = tracer.rows[-1]
        row = {"force": float(f), "success": bool(step["success"]), "cpu_s": round(time.process_time() - c0, 2)}
        if step["success"]:
            row["u"] = step["u"]
            for level in LEVELS:
                zone = nonlinear_zone(energy, tracer.state, net.positions[node], level=level, softened=True)
                row[f"zone_{level:g}"] = zone.to_dict()
        rows.append(row)
        z = row.get("zone_2", {}).get("radii", {})
        print(f"R = {radius:g} F = {f:.3g}: r(2x, 90 %) = {z.get('0.9', float('nan')):.2f}", flush=True)
    out = {"radius": radius, "seed": 1000, "law": "exp(50*x) - 1", "fiber_length": 10, "nodes": net.n_nodes,
           "node": node, "rows": rows, "command": f"python docs/nsim3d-paper/finite-size/zone.py {arg}"}
    (here / f"zone-R{radius:g}.json").write_text(json.dumps(out, indent=1) + "\n")
