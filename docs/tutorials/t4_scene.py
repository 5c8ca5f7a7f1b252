"""
# 4. A 3D scene: run it, read the verdicts, open the VTK

The paper checks NSIM where the answer is known: a 3D network of nonlinear springs around a
rigid ellipsoidal cell that contracts (Fig. 3). The simulation knows the true local stress at
every node; NSIM infers it from the stiffness k_lin a probe measures there, through a remote
reference curve and a macro calibration, exactly as on measured data. Here we run Fig. 3's
scene at the `quick` preset (a small sphere, seconds), look at what NSIM gets right, and export
the network for ParaView.
"""

# %%
# ## Run the scene
# This is `nsim scene run ellipsoid-cell --preset quick --out DIR` (`nsim_theory.cli.main` is the
# `nsim` command). `--out` writes the summary JSON, the per-probe arrays (`.npz`) and the
# network with its fields as a ParaView file (`.vtu`).
import json
import tempfile
from pathlib import Path

from nsim_theory.cli import main as nsim

work = Path(tempfile.mkdtemp())
status = nsim(["scene", "run", "ellipsoid-cell", "--preset", "quick", "--out", str(work / "run"),
               "--cache", str(work / "cache"), "--quiet"])
print("exit status", status, "; files:", sorted(p.name for p in (work / "run").iterdir()))

# %%
# ## What the run says
summary = json.loads((work / "run" / "ellipsoid-cell.json").read_text())
print(summary["message"])
print(f"{summary['nodes']} nodes, {summary['bonds']} bonds, {summary['probes']} probes")
print(f"within a factor 2 of the true stress: {summary['within_factor_2']:.2f} of the probes NSIM applies to")
print(f"k_lin / k0 along the axis {summary['stiffening_parallel']:.1f} (non-contracting cell "
      f"{summary['stiffening_parallel_control']:.2f}), across {summary['stiffening_perpendicular']:.2f}")
print(f"true stress decays as r^-{summary['decay_exponent']:.2f}; linear springs r^-"
      f"{summary['decay_exponent_linear_control']:.2f}")

# %%
# ## NSIM against the true stress, probe by probe
import matplotlib.pyplot as plt
import numpy as np

z = np.load(work / "run" / "ellipsoid-cell.npz")
ok = np.isfinite(z["probe_sigma_nsim"]) & (z["probe_sigma_true"] > 0)
fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.8))
t = z["probe_sigma_true"][ok]
a.loglog(t, z["probe_sigma_nsim"][ok], "o", ms=4, label="NSIM (lattice reference)")
line = np.array([t.min(), t.max()])
a.fill_between(line, line / 2, line * 2, color="g", alpha=0.15, label="factor 2")
a.set(xlabel="true local stress", ylabel="inferred σ_NSIM")
a.legend(fontsize=8)
b.semilogy(z["probe_r"], z["probe_k_lin"] / summary["k0"], ".", ms=4)
b.set(xlabel="distance r to the cell centre", ylabel="k_lin / k0")
fig.tight_layout()

# %%
# ## The 3D claims and their verdicts
# `nsim verify --scenes-only` judges each 3D statement of the paper (Fig. 3b-f, SI §2-3) on scene
# records: with `--records DIR` on stored ones (the repository's `docs/records`, which
# [the 3D claims page](../../verdicts-3d.md) shows), with `--preset quick --seeds 0` on fresh
# runs of every scene — a few minutes on two cores, so this page shows the command only:
#
# ```
# nsim verify --scenes-only --preset quick --seeds 0
# nsim verify --scenes-only --records docs/records
# ```
#
# ## Open it in ParaView
# `ellipsoid-cell.vtu` holds the network: points with `displacement`, `k_lin` (at the probes),
# `stress`, `sigma_rr`, `force`, `fixed`, `body`, and the bonds as lines with `tension`,
# `extension`, `length`. In ParaView: File → Open → `ellipsoid-cell.vtu`, Apply, colour by
# `tension`; a Clip along the cell's axis shows the tension lines past its tips.
import meshio

mesh = meshio.read(work / "run" / "ellipsoid-cell.vtu")
print("point data:", list(mesh.point_data), "\ncell data:", list(mesh.cell_data))
