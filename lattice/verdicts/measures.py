"""The per-seed numbers the 3D claims are judged on, computed from one record's probe arrays with
the same public functions a scene run uses (:mod:`lattice.nsim`), so a verdict is recomputed from
stored probes rather than read from a stored summary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..nsim import binned_decay, lame_sphere, log_pearson, log_regression, within_factor
from ..scenes import SceneRecord
from .core import Estimate, over_seeds

__all__ = ["Probes", "probes_of", "fraction_within", "decay_of", "edges_of", "stiffening_near",
           "lame_decay", "seed_estimate", "regression", "correlation", "NONLINEAR_RATIO", "DECAY_BINS", "DECAY_BOOT"]

#: the nonlinear regime of Fig. 3e: k_lin at least twice the remote k0 (the network has stiffened
#: two-fold, so F_eff comes from the reference's stiffening part, not its linear start)
NONLINEAR_RATIO = 2.0
#: log bins of a decay fit (as the scene runs use) and the resamplings for one seed's interval
DECAY_BINS = 8
DECAY_BOOT = 200


@dataclass(frozen=True)
class Probes:
    """One record's probes: distance (reference frame ``r``, equilibrium frame ``r_eq``), k_lin,
    true and NSIM stress, NSIM's flag, the class (``along`` / ``perpendicular`` / ``oblique`` for
    the ellipsoid, else ``all``), the remote k0, and the controls' stress at the same probes."""

    r: np.ndarray
    r_eq: np.ndarray
    k_lin: np.ndarray
    sigma_true: np.ndarray
    sigma_nsim: np.ndarray
    sigma_theory: np.ndarray
    flag: np.ndarray
    cls: np.ndarray
    k0: float
    k_lin_baseline: np.ndarray | None
    linear_stress: np.ndarray | None
    linear_r_eq: np.ndarray | None = None     # the linear control's own equilibrium distances

    @property
    def ok(self) -> np.ndarray:
        return self.flag == "ok"

    @property
    def ratio(self) -> np.ndarray:
        return self.k_lin / self.k0


def probes_of(rec: SceneRecord) -> Probes:
    """The probes of a scene record (a KeyError names a missing array)."""
    a = rec.arrays
    n = len(a["probe_r"])
    r_eq = a.get("probe_r_equilibrium", a["probe_r"])
    cls = a["probe_class"].astype(str) if "probe_class" in a else np.full(n, "all")
    return Probes(a["probe_r"], r_eq, a["probe_k_lin"], a["probe_sigma_true"], a["probe_sigma_nsim"],
                  a["probe_sigma_theory"], a["probe_flag"].astype(str), cls, float(rec.summary["k0"]),
                  a.get("probe_k_lin_baseline"), a.get("linear_stress"), a.get("linear_r_equilibrium"))


def fraction_within(estimate: np.ndarray, truth: np.ndarray, factor: float) -> tuple[float, tuple[float, float], int]:
    """(fraction of ``estimate`` within ``factor`` of ``truth``, its Wilson interval, points)."""
    f = within_factor(estimate, truth, factor)
    return f.value, f.ci, f.n


def edges_of(r: np.ndarray, bins: int = DECAY_BINS) -> np.ndarray:
    """Log-spaced bin edges over the positive, finite ``r``."""
    r = r[np.isfinite(r) & (r > 0)]
    if len(r) < 2:
        return np.array([1.0, 2.0])
    return np.geomspace(float(r.min()), float(r.max()) * (1 + 1e-9), bins + 1)


def decay_of(r: np.ndarray, sigma: np.ndarray, edges: np.ndarray, seed: int = 0,
             n_boot: int = DECAY_BOOT) -> tuple[float, tuple[float, float]]:
    """The binned power-law decay exponent p of σ ∝ r^-p with its resampling interval (``n_boot``
    resamplings; 0 when seeds give the interval)."""
    d = binned_decay(r, sigma, bins=edges, n_boot=n_boot, rng=seed)
    return d.p, d.p_ci


def stiffening_near(p: Probes, cls: str, k: np.ndarray | None = None, nearest: int = 3) -> float:
    """Median k/k0 at the ``nearest`` probes of class ``cls`` closest to the cell (``k`` default
    k_lin; the non-contracting control's k_lin when given)."""
    k = p.k_lin if k is None else k
    sel = np.nonzero((p.cls == cls) & np.isfinite(k))[0]
    if len(sel) == 0:
        return math.nan
    near = sel[np.argsort(p.r[sel])[:nearest]]
    return float(np.median(k[near]) / p.k0)


def lame_decay(rec: SceneRecord, p: Probes, edges: np.ndarray) -> float:
    """The decay exponent of the Lamé solution of the same clamped shell (cell radius, sphere
    radius, contraction from the record's parameters) over the same bins, computed afresh."""
    par = rec.summary["params"]
    if "cell_radius" in par:
        cell, contraction = float(par["cell_radius"]), float(par["contraction"])
    else:   # the ellipsoid: the sphere of its volume, a third of its axial contraction
        cell = float(np.prod(par["semi_axes"]) ** (1 / 3))
        contraction = float(par["contraction"]) / 3.0
    radius = float(rec.summary["scene_summary"]["network"]["radius"])
    lame = lame_sphere(cell, radius, contraction, k0=p.k0)
    return binned_decay(p.r, lame.sigma_rr(p.r), bins=edges, n_boot=0).p


def seed_estimate(records: list[SceneRecord], per_seed, *, interval_of_one=None, log: bool = False) -> Estimate:
    """:func:`over_seeds` of ``per_seed(record)`` over the records; ``interval_of_one(record)`` gives
    a lone seed's own interval; ``log``: a geometric mean (:func:`over_seeds`)."""
    values = [per_seed(r) for r in records]
    own = interval_of_one(records[0]) if interval_of_one is not None and len(records) == 1 else None
    return over_seeds(values, [r.seed for r in records], own_interval=own, log=log)


def regression(x: np.ndarray, y: np.ndarray):
    """The log-log regression of y on x (:func:`lattice.nsim.log_regression`)."""
    return log_regression(x, y)


def correlation(a: np.ndarray, b: np.ndarray):
    """Pearson ρ(ln a, ln b) with its Fisher interval (:func:`lattice.nsim.log_pearson`)."""
    return log_pearson(a, b)
