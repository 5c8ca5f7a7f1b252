"""Figure for docs/nsim3d.md, "The remote reference against its sphere's radius":
k_nl/k0 against F for each radius, and against R at fixed forces (from the JSON records here
and the paper-preset run's R = 25.5 reference).

    python docs/nsim3d-paper/reference-radius/plot.py   # writes docs/nsim3d_reference_radius.png
"""
import json
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

here = pathlib.Path(__file__).parent
runs = {float(p.stem.removeprefix("reference-R")): json.loads(p.read_text()) for p in here.glob("reference-R*.json")}
runs[25.5] = json.loads((here.parent / "ellipsoid-cell" / "ellipsoid-cell.json").read_text())["reference"]
radii = sorted(runs)
forces = np.array(runs[radii[0]]["forces"])
ratio = {R: np.array(runs[R]["k_nl"], float) / runs[R]["k0"] for R in radii}

fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4.2))
for i, R in enumerate(radii):
    sem = np.array(runs[R]["log_sem"], float)
    left.errorbar(forces, ratio[R], yerr=[ratio[R] * (1 - np.exp(-sem)), ratio[R] * (np.exp(sem) - 1)],
                  fmt="o-", ms=3, lw=1, color=f"C{i}", label=f"R = {R:g}")
left.set(xscale="log", yscale="log", xlabel="probe force F", ylabel="k_nl / k0",
         title="remote reference, 4 realisations each (mu = 50, L_f = 10)")
left.legend(fontsize=8)
for i, F in enumerate((10, 100, 1e3, 1e4, 1e5)):
    j = int(np.argmin(abs(np.log(forces / F))))
    right.loglog(radii, [ratio[R][j] for R in radii], "o-", color=f"C{i + 4}", label=f"F = {forces[j]:.3g}")
r = np.array([radii[0], radii[-1]])
right.loglog(r, ratio[radii[-1]][-1] * (r / r[-1]) ** -1.0, "k--", lw=0.8, label="R^-1 guide")
right.set(xlabel="radius R of the clamped sphere", ylabel="k_nl / k0", title="k_nl / k0 against R")
right.set_xticks(radii, [f"{R:g}" for R in radii])
right.minorticks_off()
right.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.0, 0.5))
fig.tight_layout()
fig.savefig(here.parent.parent / "nsim3d_reference_radius.png", dpi=110)
