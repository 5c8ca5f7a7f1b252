"""NSIM at simulated probes: σ_NSIM = a F_eff(k_lin) at each probe by the experimentalist's route
(:func:`nsim_theory.inference.infer_stress` on the reference curve) and by the theory's (the spring
law's exact F_eff, :func:`lattice.nsim.theory.theory_feff`), with the per-probe flags.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nsim_theory import Law
from nsim_theory.inference import Calibration, StressMap, infer_stress

from .reference import Reference3D
from .theory import theory_feff

__all__ = ["NsimProbes", "infer_probes"]


@dataclass(frozen=True, repr=False)
class NsimProbes:
    """NSIM at every probe by the experimentalist's route (reference curve) and the theory's
    (the spring law's exact F_eff), beside the true local stress projected on the probe
    direction. ``flag`` is :data:`nsim_theory.inference.FLAGS`; ``outside`` marks k_lin <= k0."""

    r: np.ndarray
    k_lin: np.ndarray
    sigma_true: np.ndarray
    sigma_nsim: np.ndarray
    sigma_low: np.ndarray
    sigma_high: np.ndarray
    feff: np.ndarray
    flag: np.ndarray
    sigma_theory: np.ndarray
    feff_theory: np.ndarray
    k0: float
    calibration: Calibration
    theory_calibration: Calibration | None

    @property
    def outside(self) -> np.ndarray:
        """Probes with a k_lin at or below k0 (compressed or buckled: NSIM has no answer)."""
        return np.isfinite(self.k_lin) & (self.k_lin <= self.k0)

    def flag_counts(self) -> dict[str, int]:
        vals, counts = np.unique(self.flag.astype(str), return_counts=True)
        return {str(v): int(c) for v, c in zip(vals, counts)}

    def arrays(self) -> dict[str, np.ndarray]:
        return {"r": self.r, "k_lin": self.k_lin, "sigma_true": self.sigma_true, "sigma_nsim": self.sigma_nsim,
                "sigma_low": self.sigma_low, "sigma_high": self.sigma_high, "feff": self.feff,
                "flag": self.flag.astype(str), "sigma_theory": self.sigma_theory, "feff_theory": self.feff_theory}


def infer_probes(r: np.ndarray, k_lin: np.ndarray, sigma_true: np.ndarray, reference: Reference3D,
                 calibration: Calibration, *, law: Law | str | None = None,
                 theory_calibration: Calibration | None = None, confidence: float = 0.95) -> NsimProbes:
    """NSIM at simulated probes. k_lin from linear response carries no measurement error
    (0 is passed); the reference's k0 error and the calibration's error still enter the
    intervals. The theory's route needs ``law`` and ``theory_calibration`` (else NaN)."""
    r = np.asarray(r, dtype=float)
    k = np.asarray(k_lin, dtype=float)
    s = np.asarray(sigma_true, dtype=float)
    ref = reference.to_reference()
    smap: StressMap = infer_stress(r, k, np.zeros_like(k), ref, calibration, confidence=confidence,
                                   reference_systematic=0.0)
    st = np.full(len(k), np.nan)
    ft = np.full(len(k), np.nan)
    if law is not None and theory_calibration is not None and theory_calibration.success:
        ft, _ = theory_feff(law, k / reference.k0)
        st = theory_calibration.a_Pa_per_pN * ft
    return NsimProbes(r, k, s, smap.stress_Pa, smap.stress_low_Pa, smap.stress_high_Pa, smap.F_eff_pN,
                      smap.flag.astype(str), st, ft, reference.k0, calibration, theory_calibration)
