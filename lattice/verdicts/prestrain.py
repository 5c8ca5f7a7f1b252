"""SI §3.1 / SI Fig. 6: a sphere whose shell is held at a homogeneous strain diag(γ, −γ/2, −γ/2)
along (111), a series of γ (the ``homogeneous-prestrain`` scene).
"""

from __future__ import annotations

import math

import numpy as np

from .core import Outcome, at_least, records_of, scene_claim, within
from .measures import fraction_within, probes_of, regression, seed_estimate

__all__: list[str] = []

_PRESTRAIN = ("homogeneous-prestrain",)


def _large(p) -> np.ndarray:
    """NSIM's ok probes in the upper half of the true stresses (SI Fig. 6d's 'large stress')."""
    ok = p.ok & (p.sigma_true > 0)
    return ok & (p.sigma_true >= np.median(p.sigma_true[ok])) if ok.any() else ok


@scene_claim("si.fig6d.proportional", "SI §3.1, SI Fig. 6d",
             "the inferred stress is proportional to the measured one at large stress",
             "proportionality at large stress", _PRESTRAIN,
             "every prestrain's probes along (111) that NSIM answers, upper half of the true stresses; "
             "log-log slope of σ_NSIM on σ_true read as within [0.8, 1.2]")
def _proportional(records: dict) -> Outcome:
    recs = records_of(records, "homogeneous-prestrain")

    def reg(rec):
        p = probes_of(rec)
        m = _large(p)
        return regression(p.sigma_true[m], p.sigma_nsim[m])

    est = seed_estimate(recs, lambda r: reg(r).exponent,
                        interval_of_one=lambda r: (reg(r).exponent - 1.96 * reg(r).exponent_err,
                                                   reg(r).exponent + 1.96 * reg(r).exponent_err))
    return Outcome(est, (within(est, 0.8, 1.2, "log-log slope at large stress"),),
                   f"slope {est.text()}", corrected=f"σ_NSIM ∝ σ_true^b with b = {est.text()}")


def _prefactor(rec) -> float:
    p = probes_of(rec)
    m = _large(p)
    return float(np.exp(np.mean(np.log(p.sigma_nsim[m] / p.sigma_true[m])))) if m.any() else math.nan


@scene_claim("si.3.1.factor", "SI §3.1",
             "at large stress σ_NSIM = c σ_true with a proportionality factor c of roughly 0.3",
             "~0.3", _PRESTRAIN,
             "as si.fig6d.proportional; c the geometric mean of σ_NSIM/σ_true; 'roughly' read as within a "
             "factor 1.5 of 0.3")
def _factor(records: dict) -> Outcome:
    recs = records_of(records, "homogeneous-prestrain")
    est = seed_estimate(recs, _prefactor)
    return Outcome(est, (within(est, 0.2, 0.45, "proportionality factor"),),
                   f"factor {est.text()} against the paper's ~0.3", corrected=f"factor {est.text()}")


@scene_claim("si.3.1.within_2_3", "SI §3.1",
             "the calibration captures stresses within a factor of 2-3 depending on the geometry",
             "within x2-3", _PRESTRAIN,
             "every probe NSIM answers, all prestrains; read as at least 90 % within a factor 3")
def _within_2_3(records: dict) -> Outcome:
    recs = records_of(records, "homogeneous-prestrain")

    def frac(factor):
        return lambda r: fraction_within(probes_of(r).sigma_nsim[probes_of(r).ok],
                                         probes_of(r).sigma_true[probes_of(r).ok], factor)[0]

    est = seed_estimate(recs, frac(3.0))
    two = seed_estimate(recs, frac(2.0))
    return Outcome(est, (at_least(est, 0.9, "fraction within x3"),),
                   f"within x3: {est.text()}, within x2: {two.text()}",
                   corrected=f"within x3 at a fraction {est.text()}", beside={"within x2": two})
