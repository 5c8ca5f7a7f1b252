"""NSIM's own method error at each location, read from the data's curves (and, given a law, from theory).

Eq. 1, σ = a F_eff with one constant a, is exact where the local factor a(R) = σ(R)/F(R) is flat
in the stiffening ratio R = k_lin/k0 (SI §4: the strong regime). In the two-spring model of SI §4 a
location at stiffening ratio R carries exactly σ = a(R)·F_eff, where σ(R) is the bulk stress at
K/K0 = R and F(R) the remote force at k_nl/k0 = R: the same two curves the calibration aligns
(SI §1.3), read at every R instead of averaged over a shared power-law range. So at a location
whose k_lin interval reaches the ratios [R_lo, R_hi], the stress a·F_eff is off by a factor
a(R')/a for some R' there. :func:`method_error` reports:

* the **bias range** [m_lo, m_hi] = the range of ln(a(R')/a) over R' in [R_lo, R_hi], widened to
  include 0 (so the total interval always holds NSIM's own value); [R_lo, R_hi] are the ratios
  k_nl(F')/k0 of the forces F' in the point's F_eff interval (k_lin's error and the reference's);
* the **error of that estimate**: the bootstrap spread of ln(a_b(R)/a_b) over the calibration's
  replicates (macro noise, k0 redrawn; :func:`~nsim_theory.inference.calibrate`) and the
  reference's standard error carried to F(R), in quadrature, at the R' where the bound is reached;
* the **regime** from the local exponent n(R) = d ln σ/d ln F at equal R, a straight-line fit of
  ln σ against ln F over a factor 2 in F either side (at the ends of the data, the nearest such fit):
  ``weak`` where n >= 1.5 (nearer the weak regime's σ ∝ F_eff² than NSIM's σ ∝ F_eff), ``strong``
  where n <= 1.1 (σ ∝ F_eff, Eq. 1 holds), ``crossover`` between, ``unknown`` where no a(R) is known
  (a factor given with ``--a`` and no law).

Beyond the data's a(R) the bounds are extrapolated and the point says so: below the first ratio
with the weak regime's a ∝ F for the lower bound (σ ∝ F_eff², a law with a quadratic term, SI §4),
above the last with the drift rate of its last factor 2 in R, either way.

With a law, :func:`theory_local_factor` gives the exact a(R) shape from the law-level theory
(F_eff of :func:`nsim_theory.numeric.evaluate`, σ/F_eff at k_lin/k0 = R), scaled so that its mean
of ln a over the calibrated range is the calibrated ln a (with a given factor: so that its strong
limit is that factor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Sequence

import numpy as np
from scipy import stats

from ..errors import DataError
from ..laws import Law, as_law
from ._calibration import Calibration, MacroCurve, calibrate
from ._reference import ReferenceCurve

__all__ = ["REGIMES", "MethodError", "method_error", "theory_local_factor", "local_exponent", "regime_of"]

#: Per-point regime: where NSIM's Eq. 1 is exact, and where it is an estimate with a method error.
REGIMES: dict[str, str] = {
    "strong": "σ ∝ F_eff^n with n <= 1.1 at this R: Eq. 1 holds, a(R) is flat",
    "crossover": "1.1 < n < 1.5: a(R) drifts with R; the method error is real",
    "weak": "n >= 1.5: F_eff grows like σ^(1/n), nearer the weak regime's σ^½; a(R) falls towards R = 1",
    "unknown": "no a(R) is known (a factor given without the curves); no method error",
}
WEAK_EXPONENT = 1.5
STRONG_EXPONENT = 1.1


def regime_of(exponent: np.ndarray, *, weak: float = WEAK_EXPONENT, strong: float = STRONG_EXPONENT) -> np.ndarray:
    """The regime name for each local exponent n = d ln σ / d ln F (NaN: ``unknown``)."""
    n = np.asarray(exponent, dtype=float)
    out = np.full(n.shape, "unknown", dtype=object)
    fin = np.isfinite(n)
    out[fin & (n >= weak)] = "weak"
    out[fin & (n <= strong)] = "strong"
    out[fin & (n > strong) & (n < weak)] = "crossover"
    return out


def local_exponent(ln_force: np.ndarray, ln_stress: np.ndarray, half_width: float = math.log(2.0)) -> np.ndarray:
    """d ln σ / d ln F at each grid point: the slope of a straight line through the points within
    ``half_width`` in ln F either side. Where the window does not fit inside the data (the ends),
    the value of the nearest point whose window does: a one-sided window at the top of the bulk
    ramp's smoothing spline picks up its end effect (exponential law, ramp to R = 30: n = 1.15-1.18
    at R = 20 and 1.18-1.23 at R = 25, exact 1.05 and 1.04; the last full window gives 1.11-1.13).
    NaN where no window fits."""
    x = np.asarray(ln_force, dtype=float)
    y = np.asarray(ln_stress, dtype=float)
    out = np.full(x.size, np.nan)
    good = np.isfinite(x) & np.isfinite(y)
    if good.sum() < 3:
        return out
    lo, hi = float(x[good].min()), float(x[good].max())
    inner = good & (x - half_width >= lo) & (x + half_width <= hi)
    for i in np.flatnonzero(inner):
        m = good & (np.abs(x - x[i]) <= half_width)
        if m.sum() >= 3:
            xc = x[m] - x[m].mean()
            out[i] = float(xc @ (y[m] - y[m].mean()) / (xc @ xc))
    have = np.flatnonzero(np.isfinite(out))
    if have.size:
        fill = good & ~np.isfinite(out)
        out[fill & (np.arange(x.size) < have[0])] = out[have[0]]
        out[fill & (np.arange(x.size) > have[-1])] = out[have[-1]]
    return out


@lru_cache(maxsize=32)
def _theory_table(law: Law) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ln(R − 1), ln a_law, n) on a stress grid of the law's own units, from the evaluator."""
    from ..numeric import evaluate
    s = np.geomspace(1e-6, 1e9, 1201)
    res = evaluate(law, s, errors="flag")
    ok = (res.status == 0) & np.isfinite(res.feff) & (res.feff > 0) & (res.k_lin > float(law.k0))
    s, F, k = s[ok], np.asarray(res.feff)[ok], np.asarray(res.k_lin)[ok]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.log(k / float(law.k0) - 1.0)
    keep = np.isfinite(x) & np.concatenate([[True], np.diff(x) > 0])
    s, F, x = s[keep], F[keep], x[keep]
    n = np.gradient(np.log(s), np.log(F))
    return x, np.log(s / F), n


def theory_local_factor(law: Law | str, ratio: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The law-level theory's a(R) = σ/F_eff at k_lin/k0 = R, in the law's own units (so up to the
    constant S/F_s of stress to force units), its local exponent n(R), and its strong limit
    (the value at the largest R the evaluator reaches). NaN at R <= 1 or beyond that R."""
    law = as_law(law)
    x, ln_a, n = _theory_table(law)
    R = np.atleast_1d(np.asarray(ratio, dtype=float))
    with np.errstate(divide="ignore", invalid="ignore"):
        xr = np.log(R - 1.0)
    inside = np.isfinite(xr) & (xr >= x[0]) & (xr <= x[-1])
    a = np.where(inside, np.exp(np.interp(xr, x, ln_a)), np.nan)
    return a, np.where(inside, np.interp(xr, x, n), np.nan), float(math.exp(ln_a[-1]))


@dataclass(frozen=True)
class MethodError:
    """NSIM's method error at each location (module docstring). ``ln_low <= 0 <= ln_high`` bound
    ln(σ_in / (a F_eff)) from the method alone at ``confidence``: the bias range widened by z times
    its own error. :meth:`total` combines it with a measurement-and-calibration interval."""

    success: bool
    status: str
    message: str
    source: str                     # "data" (the curves), "theory" (a law with a given factor), "none"
    ratio: np.ndarray = field(repr=False)            # k_lin / k0
    ratio_low: np.ndarray = field(repr=False)        # the range the k_lin interval reaches
    ratio_high: np.ndarray = field(repr=False)
    bias_low: np.ndarray = field(repr=False)         # m_lo <= 0: min ln(a(R')/a) over the range
    bias_high: np.ndarray = field(repr=False)        # m_hi >= 0
    err_low: np.ndarray = field(repr=False)          # 1-sigma error of the estimate where each bound is reached
    err_high: np.ndarray = field(repr=False)
    a_local_Pa_per_pN: np.ndarray = field(repr=False)    # the data's a(R) at the point's R
    exponent: np.ndarray = field(repr=False)         # n(R) = d ln σ / d ln F
    regime: np.ndarray = field(repr=False)
    extrapolated: np.ndarray = field(repr=False)     # the range leaves the data's a(R)
    a_theory_Pa_per_pN: np.ndarray = field(repr=False)   # the law's exact a(R), scaled (NaN without a law)
    regime_theory: np.ndarray = field(repr=False)   # "" without a law
    a_Pa_per_pN: float = math.nan
    confidence: float = 0.95
    curve_ratio: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)   # the a(R) grid
    curve_a_Pa_per_pN: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    curve_err: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)     # 1-sigma of ln(a(R)/a)
    curve_exponent: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    curve_a_theory_Pa_per_pN: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)

    @property
    def z(self) -> float:
        return float(stats.norm.ppf(0.5 + self.confidence / 2))

    @property
    def ln_low(self) -> np.ndarray:
        return np.minimum(self.bias_low - self.z * self.err_low, 0.0)

    @property
    def ln_high(self) -> np.ndarray:
        return np.maximum(self.bias_high + self.z * self.err_high, 0.0)

    def total(self, stress: np.ndarray, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The interval on the input stress from NSIM's value and its measurement-and-calibration
        interval [low, high]: the bias range added to it, the estimate's error in quadrature with
        its half-widths. Where no method error is known (NaN) the interval is returned as given."""
        s, lo, hi = (np.asarray(v, dtype=float) for v in (stress, low, high))
        with np.errstate(divide="ignore", invalid="ignore"):
            e_lo, e_hi = np.log(s / lo), np.log(hi / s)
            t_lo = s * np.exp(self.bias_low - np.hypot(e_lo, self.z * self.err_low))
            t_hi = s * np.exp(self.bias_high + np.hypot(e_hi, self.z * self.err_high))
        known = np.isfinite(self.bias_low) & np.isfinite(self.bias_high)
        return np.where(known, np.minimum(t_lo, lo), lo), np.where(known, np.maximum(t_hi, hi), hi)


def _drift_at(ratio: np.ndarray, force: np.ndarray, grid: np.ndarray, grid_force: np.ndarray, drift: np.ndarray,
              top_rate: float, side: str) -> tuple[np.ndarray, np.ndarray]:
    """ln(a(R)/a) at the ratios ``ratio`` (remote forces ``force``) for one bound (``side``: low,
    mid or high), extrapolated beyond the grid (module docstring); and which values are."""
    R, F = np.asarray(ratio, dtype=float), np.asarray(force, dtype=float)
    d = np.interp(np.log(R), np.log(grid), drift)
    below, above = R < grid[0], R > grid[-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        weak = drift[0] + np.log(F / grid_force[0])      # a ∝ F in the weak regime (σ ∝ F²)
        up = top_rate * np.log(R / grid[-1])
    if side in ("low", "mid"):
        d = np.where(below, np.minimum(weak, drift[0]), d)
    d = np.where(above, d + {"low": -1.0, "mid": 0.0, "high": 1.0}[side] * up, d)
    return d, below | above


def method_error(k_lin_pN_per_um: Sequence[float] | np.ndarray, reference: ReferenceCurve,
                 calibration: Calibration | MacroCurve, *,
                 k_lin_err_pN_per_um: Sequence[float] | np.ndarray | None = None, confidence: float = 0.95,
                 law: Law | str | None = None, reference_systematic: float = 0.02, n_boot: int = 200,
                 rng: np.random.Generator | int | None = 0) -> MethodError:
    """NSIM's method error at stiffnesses ``k_lin_pN_per_um`` (module docstring).

    ``calibration``: a :class:`Calibration` from :func:`calibrate` (it carries the data's a(R) and
    its bootstrap spread), or the bulk :class:`MacroCurve`, then calibrated here with ``n_boot``
    replicates seeded by ``rng``. A factor given without curves (:meth:`Calibration.given`) has no
    a(R): with ``law`` the theory's a(R) is used, scaled so its strong limit is that factor (source
    ``theory``), else every point is ``unknown`` with NaN bounds (source ``none``).
    ``k_lin_err_pN_per_um``: the 1-sigma errors of k_lin (default 0). The ratios a point can
    reach are those of its F_eff interval, as :func:`~nsim_theory.inference.infer_stress` makes it
    (k_lin's error, the reference's standard error at F_eff and ``reference_systematic``, at
    ``confidence``): R' = k_nl(F')/k0 for F' in it. A point whose interval reaches F' = 0 gets NaN
    bounds (``infer_stress`` flags it ``below_k0``).
    """
    k = np.atleast_1d(np.asarray(k_lin_pN_per_um, dtype=float))
    dk = np.zeros_like(k) if k_lin_err_pN_per_um is None else np.atleast_1d(np.asarray(k_lin_err_pN_per_um, float))
    if k.ndim != 1 or dk.shape != k.shape:
        raise DataError("k_lin_pN_per_um and k_lin_err_pN_per_um must be 1-D of equal length")
    if not 0 < confidence < 1:
        raise DataError(f"confidence must lie in (0, 1), got {confidence}")
    if isinstance(calibration, MacroCurve):
        calibration = calibrate(reference, calibration, n_boot=n_boot, rng=rng)
    if not calibration.success:
        raise DataError(f"the calibration failed ({calibration.status}: {calibration.message})",
                        column="a_Pa_per_pN")
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    n = k.size
    nan = np.full(n, np.nan)
    k0 = reference.k0_pN_per_um
    R = k / k0
    with np.errstate(divide="ignore", invalid="ignore"):
        F_c = reference.invert(k)
        dln = np.sqrt((dk / k) ** 2 + reference.log_sem_at(np.nan_to_num(F_c)) ** 2 + reference_systematic ** 2)
        F_lo, F_hi = reference.invert(k * np.exp(-z * dln)), reference.invert(k * np.exp(z * dln))
    F_lo = np.where(F_lo > 0, F_lo, np.nan)
    R_lo, R_hi = reference.k_nl(F_lo) / k0, reference.k_nl(F_hi) / k0
    a = calibration.a_Pa_per_pN
    law_obj = as_law(law) if law is not None else None
    grid = np.asarray(calibration.local_ratio, dtype=float)
    source = "data" if grid.size >= 3 else "theory" if law_obj is not None else "none"
    if source == "none":
        return MethodError(True, "no_method_error", "no a(R): the factor was given without the curves; the "
                           "intervals carry no method error (calibrate with the bulk curve, or name a law)",
                           "none", R, R_lo, R_hi, nan, nan, nan, nan, nan, nan,
                           np.full(n, "unknown", dtype=object), np.zeros(n, bool), nan,
                           np.full(n, "", dtype=object), a, confidence)
    th_a = th_n = np.full(n, np.nan)
    th_curve = np.empty(0)
    th_scale = math.nan
    if law_obj is not None:
        lo_c, hi_c = calibration.stiffening_range
        if source == "data" and math.isfinite(lo_c) and hi_c > lo_c:
            shape = theory_local_factor(law_obj, np.geomspace(lo_c, hi_c, 200))[0]
            th_scale = a / float(np.exp(np.nanmean(np.log(shape))))
        else:
            th_scale = a / theory_local_factor(law_obj, [2.0])[2]
        th_a, th_n, _ = theory_local_factor(law_obj, R)
        th_a = th_a * th_scale
    if source == "theory":
        grid = np.geomspace(1.001, 1e4, 400)
        shape, ex, _ = theory_local_factor(law_obj, grid)
        keep = np.isfinite(shape)
        grid, drift, ex = grid[keep], np.log(shape[keep] * th_scale / a), ex[keep]
        sd = np.zeros(grid.size)
        th_curve = shape[keep] * th_scale
    else:
        drift = np.asarray(calibration.local_ln_a, dtype=float) - math.log(a)
        lnF = np.asarray(calibration.local_ln_force, dtype=float)
        keep = np.isfinite(drift) & np.isfinite(lnF)
        grid, drift, lnF = grid[keep], drift[keep], lnF[keep]
        boot = np.asarray(calibration.local_drift_sd, dtype=float)[keep]
        ex = local_exponent(lnF, drift + lnF)
        # the reference's standard error at F(R), carried to ln F(R) by the micro exponent d ln R / d ln F
        s_micro = 1.0 / np.clip(np.gradient(lnF, np.log(grid)), 1e-12, None)
        ref_err = np.asarray(reference.log_sem_at(np.exp(lnF)), dtype=float) / np.clip(s_micro, 1e-6, None)
        sd = np.hypot(np.nan_to_num(boot, nan=0.0), ref_err)
        if law_obj is not None:
            th_curve = theory_local_factor(law_obj, grid)[0] * th_scale
    top = grid[-1] / 2.0 if grid[-1] / 2.0 > grid[0] else grid[0]
    top_rate = abs(float(drift[-1] - np.interp(math.log(top), np.log(grid), drift)) / math.log(grid[-1] / top))
    gF = np.asarray(reference.invert(grid * k0), dtype=float)      # F(R) on the grid, from the reference
    b_lo, b_hi, e_lo, e_hi = (nan.copy() for _ in range(4))
    extrap = np.zeros(n, dtype=bool)
    usable = np.isfinite(R) & (R > 0) & np.isfinite(R_lo) & np.isfinite(R_hi)
    for i in np.flatnonzero(usable):
        inside = (grid > R_lo[i]) & (grid < R_hi[i])
        pts = np.concatenate([[R_lo[i], R_hi[i]], grid[inside]])
        fs = np.concatenate([[F_lo[i], F_hi[i]], gF[inside]])
        lo_d, x1 = _drift_at(pts, fs, grid, gF, drift, top_rate, "low")
        hi_d, x2 = _drift_at(pts, fs, grid, gF, drift, top_rate, "high")
        err = np.interp(np.log(pts), np.log(grid), sd)
        j, m = int(np.argmin(lo_d)), int(np.argmax(hi_d))
        b_lo[i], e_lo[i] = min(float(lo_d[j]), 0.0), float(err[j])
        b_hi[i], e_hi[i] = max(float(hi_d[m]), 0.0), float(err[m])
        extrap[i] = bool(x1.any() or x2.any())
    Rm = np.where(usable, R, grid[0])
    mid, _ = _drift_at(Rm, np.where(usable, F_c, gF[0]), grid, gF, drift, top_rate, "mid")
    a_loc = np.where(usable, a * np.exp(mid), np.nan)
    n_pt = np.where(usable, np.interp(np.log(Rm), np.log(grid), ex), np.nan)
    regime = regime_of(n_pt)
    regime_th = regime_of(th_n) if law_obj is not None else np.full(n, "", dtype=object)
    n_ex = int(extrap.sum())
    counts = {g: int(np.sum(regime[usable] == g)) for g in ("weak", "crossover", "strong", "unknown")}
    msg = (f"method error from the {source}'s a(R) over R = {grid[0]:.3g}..{grid[-1]:.3g}: "
           + ", ".join(f"{v} {g}" for g, v in counts.items() if v)
           + (f"; {n_ex} point(s) extrapolated beyond it" if n_ex else ""))
    return MethodError(True, "ok", msg, source, R, R_lo, R_hi, b_lo, b_hi, e_lo, e_hi, a_loc, n_pt, regime,
                       extrap, th_a, regime_th, a, confidence, grid, a * np.exp(drift), sd, ex, th_curve)
