"""
# 5. A sweep over seeds, on Dask or a process pool

One network is one draw of the fibre disorder. `nsim scene sweep` runs a scene once per seed
(and per value of any `--set KEY=V1,V2`), writes each task's result atomically (an
interrupted sweep resumes), stores a record per task that `nsim verify --scenes-only --records`
can judge, and aggregates every number over the seeds with its 95 % interval.
"""

# %%
# ## Run the sweep
# On a Dask `LocalCluster` when Dask is installed (`pip install ".[dask]"`), else on the default
# process pool: `nsim scene sweep pinned-sphere --preset quick --seeds 0 1 --scheduler dask
# --out DIR --json`. Both start worker processes by `spawn`, which re-imports the main script in
# each worker, so a script that sweeps from Python needs an `if __name__ == "__main__":` guard;
# running `nsim` as its own process (`python -m nsim_theory`) needs none.
import importlib.util
import json
import subprocess
import sys
import tempfile
from pathlib import Path

scheduler = "dask" if importlib.util.find_spec("distributed") else "processes"
work = Path(tempfile.mkdtemp())
run = subprocess.run([sys.executable, "-m", "nsim_theory", "scene", "sweep", "pinned-sphere", "--preset", "quick",
                      "--seeds", "0", "1", "--scheduler", scheduler, "--out", str(work / "sweep"), "--json"],
                     capture_output=True, text=True)
result = json.loads(run.stdout)
print("scheduler", scheduler, "; exit status", run.returncode)
for task in result["tasks"]:
    print(f"seed {task['seed']}: {task['status']}, success {task['success']}, {task['wall_s']:.1f} s")

# %%
# ## The aggregate over seeds
# Every numeric leaf of the scene's summary, with n, mean, standard deviation and the
# Student-t 95 % interval over the seeds:
agg = result["aggregate"][0]["scalars"]
for key in ("within_factor_2", "decay_exponent", "decay_exponent_linear_control", "rho_klin_sigma"):
    a = agg[key]
    print(f"{key:>30}: mean {a['mean']:.3f}, sd {a['std']:.3f}, 95 % interval [{a['ci95'][0]:.3f}, "
          f"{a['ci95'][1]:.3f}], per seed {[round(v, 3) for v in a['values']]}")

# %%
# ## The records, judged
# Each task stored `records/pinned-sphere/quick/seed-S.json` and `.npz`; the 3D claims that the
# pinned sphere decides are judged on them:
records = work / "sweep" / "records"
print(sorted(str(p.relative_to(records)) for p in records.rglob("*.json")))
