"""The factor a (Eq. 1) of each reference radius, on the default preset's box (8^3 isotropic,
L_f = 10, 30 strains, seed 0; SI §3.4), by the same calibrate_3d the scenes use.

    python docs/nsim3d-paper/reference-radius/calibrate.py   # writes calibration.json here
"""
import json
import pathlib

import numpy as np

from lattice.nsim import Reference3D, calibrate_3d, macro_rheology

here = pathlib.Path(__file__).parent
records = {float(p.stem.removeprefix("reference-R")): json.loads(p.read_text()) for p in here.glob("reference-R*.json")}
records[25.5] = json.loads((here.parent / "ellipsoid-cell" / "ellipsoid-cell.json").read_text())["reference"]


def reference(d: dict) -> Reference3D:
    """The averaged curve of a record (the per-realisation arrays are not kept there)."""
    arr = {k: np.array(d[k], dtype=float) for k in ("forces", "k_nl", "log_spread", "log_sem", "n_curves")}
    none = np.full((len(d["seeds"]), len(d["forces"])), np.nan)
    return Reference3D(arr["forces"], arr["k_nl"], arr["log_spread"], arr["log_sem"], arr["n_curves"].astype(int),
                       d["k0"], d["k0_err"], d["k0_spread"], none, none, np.full(len(d["seeds"]), np.nan),
                       tuple(d["seeds"]), dict(d["params"]), 0.0)


mac = macro_rheology("exponential", 8, "isotropic", strains=np.geomspace(1e-5, 0.46, 30), fiber_length=10,
                     seed=0, mu=50.0)
out = {"macro": mac.message, "command": "python docs/nsim3d-paper/reference-radius/calibrate.py"}
for radius in sorted(records):
    cal = calibrate_3d(reference(records[radius]), mac)
    out[f"R={radius:g}"] = {"a": cal.a_Pa_per_pN, "a_err": cal.a_err_Pa_per_pN, "ln_a_err": cal.ln_a_err,
                            "stiffening_range": list(cal.stiffening_range), "message": cal.message}
    print(f"R = {radius:g}: a = {cal.a_Pa_per_pN:.4g} ± {cal.ln_a_err:.2g} (ln), range {cal.stiffening_range}")
(here / "calibration.json").write_text(json.dumps(out, indent=1) + "\n")
