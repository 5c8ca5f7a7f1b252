"""
# 3. From tweezer traces and bulk rheology to σ(r)

The experiment of the paper's Fig. 4: an optical tweezer pulls a bead through the network at
locations around a contracting cell and far from it (the *remote* reference), and a rheometer
ramps the bulk gel. `nsim infer` turns the voltage traces and the ramp into the local stress
at each location, with a 95 % interval and a flag wherever NSIM does not apply:
traces → F(x), k_nl(F), k_lin (SI §1.1); remote curves → one reference k_nl(F) (SI §1.2);
micro against macro → the factor a (SI §1.3); k_lin → F_eff → σ = a F_eff (Eq. 1).

We make a synthetic data set whose true stresses are known, run the analysis, and compare.
"""

# %%
# ## A data set with a known answer
# `--make-synthetic` writes the traces (`time_s, voltage_V`, one CSV per pull),
# `locations.csv` (which traces belong where, the distance r to the cell, the instrument's
# constants), the bulk ramp `macro.csv` (`strain, stress_Pa`) and `truth.csv`.
# `nsim_theory.cli.main` is the `nsim` command: it takes the arguments as a list and returns
# the exit status.
import csv
import tempfile
from pathlib import Path

from nsim_theory.cli import main as nsim

work = Path(tempfile.mkdtemp())
assert nsim(["infer", "--make-synthetic", str(work / "syn"), "--law", "cubic"]) == 0
print(sorted(p.name for p in (work / "syn").iterdir()))
print((work / "syn" / "locations.csv").read_text().splitlines()[:4])

# %%
# ## The analysis
# The same command runs on measured data. Fewer bootstrap replicates than the defaults keep
# this page quick to build; the defaults (`--n-boot 4000`, `--calibration-boot 200`) are what
# a paper's numbers should use.
status = nsim(["infer", "--traces", str(work / "syn" / "traces"), "--locations", str(work / "syn" / "locations.csv"),
               "--macro", str(work / "syn" / "macro.csv"), "--out", str(work / "res"),
               "--n-boot", "1000", "--calibration-boot", "40", "--no-figures"])
assert status == 0

# %%
# ## Inferred against true stress
# `stress.csv` has one row per location: the stress, its total interval, the measurement and
# method parts, and `flag` (`ok`, or why NSIM does not apply: `below_k0` where the network is
# not stiffer than the remote reference).
def rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


truth = {r["location_id"]: r for r in rows(work / "syn" / "truth.csv")}
stress = rows(work / "res" / "stress.csv")
for r in stress:
    t = float(truth[r["location_id"]]["stress_true_Pa"])
    if r["flag"] == "ok":
        lo, hi = float(r["stress_low_Pa"]), float(r["stress_high_Pa"])
        print(f"{r['location_id']}  r = {float(r['r_um']):5.2f} um  sigma = {float(r['stress_Pa']):7.2f} Pa "
              f"[{lo:7.2f}, {hi:7.2f}]  true {t:7.2f}  covered: {lo <= t <= hi}")
    else:
        print(f"{r['location_id']}  r = {float(r['r_um']):5.2f} um  {r['flag']} (true {t:.2f} Pa)")

# %%
# ## σ(r) with intervals
import matplotlib.pyplot as plt

ok = [r for r in stress if r["flag"] == "ok"]
rr = [float(r["r_um"]) for r in ok]
s = [float(r["stress_Pa"]) for r in ok]
err = [[si - float(r["stress_low_Pa"]) for si, r in zip(s, ok)],
       [float(r["stress_high_Pa"]) - si for si, r in zip(s, ok)]]
fig, ax = plt.subplots(figsize=(6, 3.8))
ax.errorbar(rr, s, yerr=err, fmt="o", capsize=3, label="NSIM, 95 % interval")
tr = sorted((float(t["r_um"]), float(t["stress_true_Pa"])) for t in truth.values() if t["location_id"].startswith("cell"))
ax.loglog([a for a, _ in tr], [b for _, b in tr], "k.", label="true stress")
ax.set(xlabel="distance to the cell r (µm)", ylabel="σ (Pa)", title="synthetic cubic network")
ax.legend()
fig.tight_layout()

# %%
# The decay exponent p of σ ∝ r^-p comes with a bootstrap interval (`summary.json`,
# `decay`): the paper's r^-2 (rope-like) against the r^-3 of a linear medium.
import json

decay = json.loads((work / "res" / "summary.json").read_text())["decay"]
print(decay["message"])
