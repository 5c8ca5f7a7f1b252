"""SI §3.4 / SI Fig. 8: the macro calibration's three strain geometries (the ``macro-calibration``
scene), judged on the pinned sphere's probes.
"""

from __future__ import annotations

import math

import numpy as np

from ..nsim import GEOMETRIES
from .core import Outcome, at_most, records_of, scene_claim
from .measures import probes_of, seed_estimate

__all__: list[str] = []


@scene_claim("si.fig8.isotropic", "SI §3.4, SI Fig. 8",
             "of the three strain geometries, the isotropic dilation gives the most accurate conversion factor",
             "isotropic most accurate", ("macro-calibration", "pinned-sphere"),
             "each geometry's factor a (the macro-calibration scene) applied to the pinned sphere's ok probes "
             "(σ_NSIM scales with a): accuracy = median |ln(σ_NSIM/σ_true)|; the isotropic error minus the best "
             "other geometry's, read as <= 0")
def _isotropic(records: dict) -> Outcome:
    macro = records_of(records, "macro-calibration")[0]
    a = macro.summary["calibration_a"]
    spheres = records_of(records, "pinned-sphere")

    def err(geo):
        def per(rec):
            p = probes_of(rec)
            scale = a[geo] / a["isotropic"]
            q = scale * p.sigma_nsim[p.ok] / p.sigma_true[p.ok]
            q = q[np.isfinite(q) & (q > 0)]
            return float(np.median(np.abs(np.log(q)))) if len(q) else math.nan
        return per

    errors = {g: seed_estimate(spheres, err(g)) for g in GEOMETRIES}
    others = [g for g in GEOMETRIES if g != "isotropic"]
    margin = seed_estimate(spheres, lambda r: err("isotropic")(r) - min(err(g)(r) for g in others))
    best = min(GEOMETRIES, key=lambda g: errors[g].value if math.isfinite(errors[g].value) else math.inf)
    return Outcome(margin, (at_most(margin, 0.0, "isotropic error minus the best other"),),
                   "median |ln σ_NSIM/σ_true|: " + ", ".join(f"{g} {errors[g].text()}" for g in GEOMETRIES) +
                   "; factors a: " + ", ".join(f"{g} {a[g]:.3g}" for g in GEOMETRIES),
                   corrected=f"the {best} geometry is the most accurate here",
                   beside={f"error, {g}": errors[g] for g in GEOMETRIES})
