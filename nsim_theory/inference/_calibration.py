"""Bulk rheology K(σ) and the force-to-stress factor a of Eq. 1 (SI §1.3, Supp. Fig. 5).

The micro curve k_nl(F) is shifted vertically so its linear regime meets the macro
K(σ) (factor K0/k0), then horizontally by σ = a F so the nonlinear regimes meet in
log-log. Here both shifts are done at equal stiffening ratio R = K/K0 = k_nl/k0:
for each R in the range where both curves follow one shared power law,
a(R) = σ(R) / F(R); a is their geometric mean and its uncertainty combines their
scatter (the curves are not exactly parallel), the sensitivity of a to the choice of
that range, and the errors of the vertical shift and of the reference. The same two curves,
read at every R, give the local a(R) behind each location's method error.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import make_smoothing_spline
from scipy.optimize import minimize_scalar

from ..errors import DataError
from ._reference import ReferenceCurve, isotonic_increasing

__all__ = ["MacroCurve", "macro_modulus", "Calibration", "calibrate", "curves_at_ratio"]


@dataclass(frozen=True)
class MacroCurve:
    """Differential modulus K = dσ/dγ of a bulk strain ramp, from a log-log smoothing spline."""

    success: bool
    status: str
    message: str
    strain: np.ndarray = field(repr=False)
    stress_Pa: np.ndarray = field(repr=False)   # smoothed by the spline
    K_Pa: np.ndarray = field(repr=False)          # at each data point (spline)
    K0_Pa: float = math.nan
    K0_err_Pa: float = math.nan
    n_linear: int = 0
    stress_raw_Pa: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)  # as measured
    log_strain_knots: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    lam: float = math.nan     # the smoothing parameter used

    def stiffening(self) -> tuple[np.ndarray, np.ndarray]:
        """(stress_Pa, K/K0) with K/K0 made non-decreasing, for inversion."""
        return self.stress_Pa, np.exp(isotonic_increasing(np.log(self.K_Pa / self.K0_Pa)))


def _gcv_lambda(u: np.ndarray, y: np.ndarray, fitted: np.ndarray) -> float:
    """The smoothing parameter of a GCV fit (which scipy does not return): the λ whose
    fit reproduces ``fitted``, by a bounded search in log λ."""
    def miss(loglam: float) -> float:
        return float(np.sum((make_smoothing_spline(u, y, lam=math.exp(loglam))(u) - fitted) ** 2))
    best = min(np.linspace(-30.0, 10.0, 21), key=miss)
    res = minimize_scalar(miss, bounds=(best - 2.0, best + 2.0), method="bounded",
                          options={"xatol": 1e-3})
    return math.exp(float(res.x))


def macro_modulus(strain: np.ndarray, stress_Pa: np.ndarray, *, linear_tol: float = 0.1,
                  file: str | None = None, lam: float | None = None) -> MacroCurve:
    """K(σ) from a strain ramp. Rows with strain = 0 are dropped; others need stress > 0.

    The linear regime is the run of smallest strains where the spline's K stays
    within ``linear_tol`` of its first value; K0 is the mean of σ/γ there. ``lam``: the
    spline's smoothing parameter (default: generalised cross-validation).
    """
    g = np.asarray(strain, dtype=float)
    s = np.asarray(stress_Pa, dtype=float)
    keep = g > 0
    rows = np.flatnonzero(keep) + 1
    g, s = g[keep], s[keep]
    if g.size < 8:
        raise DataError(f"{g.size} rows with strain > 0; a strain ramp needs at least 8",
                        file=file, column="strain")
    if np.any(np.diff(g) <= 0):
        j = int(np.argmax(np.diff(g) <= 0)) + 1
        raise DataError("strain must increase strictly; sort the file", file=file, column="strain",
                        row=int(rows[j]))
    if np.any(s <= 0):
        j = int(np.argmax(s <= 0))
        raise DataError(f"stress {s[j]:g} Pa at strain {g[j]:g} must be > 0 (a tensile ramp)",
                        file=file, column="stress_Pa", row=int(rows[j]))
    u, y = np.log(g), np.log(s)
    spl = make_smoothing_spline(u, y, lam=lam)
    slope = spl.derivative()(u)
    s_fit = np.exp(spl(u))
    K = s_fit / g * slope
    if np.any(K <= 0):
        j = int(np.argmax(K <= 0))
        raise DataError(f"the stress decreases near strain {g[j]:g}: K = dσ/dγ <= 0, so K(σ) cannot "
                        "be inverted", file=file, column="stress_Pa", row=int(rows[j]))
    lin = np.abs(K / K[0] - 1) <= linear_tol
    n_lin = int(np.argmin(lin)) if not lin.all() else lin.size
    n_lin = max(n_lin, 3)
    ratio = s[:n_lin] / g[:n_lin]
    K0 = float(np.mean(ratio))
    K0_err = float(np.std(ratio, ddof=1) / math.sqrt(n_lin))
    return MacroCurve(True, "ok", f"{g.size} points; linear regime: first {n_lin} points, "
                      f"K0 = {K0:.4g} ± {K0_err:.2g} Pa", g, s_fit, K, K0, K0_err, n_lin, s, u,
                      float(lam) if lam is not None else math.nan)


@dataclass(frozen=True)
class Calibration:
    """The factor a (σ = a F_eff, Pa per pN) and how it was found."""

    success: bool
    status: str
    message: str
    a_Pa_per_pN: float = math.nan
    a_err_Pa_per_pN: float = math.nan     # one standard deviation
    ln_a_err: float = math.nan
    vertical_shift_per_um: float = math.nan   # K0 / k0, (Pa) / (pN/um)
    stiffening_range: tuple[float, float] = (math.nan, math.nan)
    stress_range_Pa: tuple[float, float] = (math.nan, math.nan)
    force_range_pN: tuple[float, float] = (math.nan, math.nan)
    exponent_macro: float = math.nan      # mean d ln K / d ln σ over the range
    exponent_micro: float = math.nan      # mean d ln k_nl / d ln F over the range
    n_points: int = 0
    ln_a_err_range: float = math.nan      # the range-choice part of ln_a_err
    ln_a_err_boot: float = math.nan       # bootstrap spread of ln a (range choice included)
    n_boot: int = 0
    ratio_grid: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    a_of_ratio: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    in_range: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=bool), repr=False)
    # the local factor a(R) on a grid from just above R = 1 to the top of both curves (the method error)
    local_ratio: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    local_ln_a: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    local_ln_force: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)   # ln F(R), pN
    local_drift_sd: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)   # bootstrap sd of ln(a(R)/a)

    @classmethod
    def given(cls, a_Pa_per_pN: float, a_err_Pa_per_pN: float = 0.0, source: str = "given") -> "Calibration":
        """A factor known from elsewhere (e.g. the paper's ~2 Pa/pN for collagen)."""
        if not (math.isfinite(a_Pa_per_pN) and a_Pa_per_pN > 0 and a_err_Pa_per_pN >= 0):
            raise DataError(f"a must be > 0 with a non-negative error, got {a_Pa_per_pN} ± {a_err_Pa_per_pN}",
                            column="a_Pa_per_pN")
        return cls(True, "given", f"a = {a_Pa_per_pN:g} Pa/pN ({source})", a_Pa_per_pN, a_err_Pa_per_pN,
                   a_err_Pa_per_pN / a_Pa_per_pN)


def curves_at_ratio(reference: ReferenceCurve, macro: MacroCurve,
                    ratio: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ln σ(R), F(R)): the bulk stress where K/K0 = R and the remote force where k_nl/k0 = R.

    Both stiffening curves are non-decreasing (isotonic); a ramp of 1e-9 makes their plateaus
    strictly increasing so they invert. Outside a curve's range the value of its end is returned.
    """
    R = np.asarray(ratio, dtype=float)
    sig, r_macro = macro.stiffening()
    lnsig = np.interp(np.log(R), np.log(r_macro) + np.linspace(0, 1e-9, r_macro.size), np.log(sig))
    r_micro = reference.k_nl_pN_per_um / reference.k0_pN_per_um
    F = np.interp(R, r_micro + np.linspace(0, 1e-9, r_micro.size), reference.force_pN)
    return lnsig, F


def local_grid(reference: ReferenceCurve, macro: MacroCurve, points: int = 120,
               start: float = 1.02) -> np.ndarray:
    """Stiffening ratios from just above 1 (and above where either curve starts) to the top of both."""
    r_micro = reference.k_nl_pN_per_um / reference.k0_pN_per_um
    r_macro = macro.stiffening()[1]
    lo = max(start, float(r_micro[0]) * 1.001, float(r_macro[0]) * 1.001)
    hi = min(float(r_micro[-1]), float(r_macro[-1]))
    return np.geomspace(lo, hi, points) if hi > lo * 1.01 else np.empty(0)


def _local_ln_a(reference: ReferenceCurve, macro: MacroCurve, ratio: np.ndarray) -> np.ndarray:
    """ln a(R) = ln σ(R) − ln F(R) at each R, NaN where R lies beyond either curve or F(R) = 0."""
    lnsig, F = curves_at_ratio(reference, macro, ratio)
    top = min(float(reference.k_nl_pN_per_um[-1] / reference.k0_pN_per_um), float(macro.stiffening()[1][-1]))
    with np.errstate(divide="ignore", invalid="ignore"):
        out = lnsig - np.log(F)
    return np.where((F > 0) & (ratio <= top), out, np.nan)


def _longest_run(good: np.ndarray, max_gap: int) -> tuple[int, int]:
    """[start, stop) of the longest run of True, bridging gaps of at most ``max_gap`` False."""
    idx = np.flatnonzero(good)
    if idx.size == 0:
        return (0, 0)
    best, start, prev = (0, 0), int(idx[0]), int(idx[0])
    for i in list(idx[1:]) + [None]:
        if i is None or i - prev - 1 > max_gap:
            if prev + 1 - start > best[1] - best[0]:
                best = (start, prev + 1)
            if i is None:
                break
            start = int(i)
        prev = int(i)
    return best


def calibrate(reference: ReferenceCurve, macro: MacroCurve, *, min_ratio: float = 1.5,
              min_exponent: float = 0.2, slope_tol: float = 0.2, min_points: int = 5,
              grid_points: int = 80, max_gap: int = 5,
              tolerance_factors: tuple[float, ...] = (0.5, 1.5), n_boot: int = 200,
              rng: np.random.Generator | int | None = 0, local_points: int = 120) -> Calibration:
    """Find a by aligning micro k_nl(F) and macro K(σ) (SI §1.3).

    The shared power-law range is the longest run of stiffening ratios
    R >= ``min_ratio`` where both local exponents exceed ``min_exponent`` and differ by
    at most ``slope_tol`` (relative); gaps of up to ``max_gap`` grid points (noise in the
    local exponents) do not end a run. Non-convergence (no such range) is data:
    ``success=False`` with the reason.

    The error of ln a combines, in quadrature: the scatter of ln a(R) over the range,
    the error of the vertical shift (K0 and k0) and of the reference, each divided by the
    mean exponent, and the *range choice*: a(R) drifts with R when the curves are not
    exactly parallel, so a depends on which range is picked. That term is half the spread
    of a over the ranges picked with ``slope_tol`` times each of ``tolerance_factors``
    (and ``slope_tol`` itself).

    That term alone under-covers: where a(R) drifts (``powerlaw_buckling``, ``wlc``: a
    rises by 30-40 % over R = 2.6-30), the noise of the macro ramp moves the picked range
    by more than the tolerance spread (on synthetic data the range R = 4.5-18 of the
    exact curves becomes 1.6-4.0 with noise: a −19 %, reported ±12 %). So the whole calibration is
    also redone on ``n_boot`` bootstrap replicates: the macro ramp with its log residuals
    about the spline resampled, and k0 and K0 redrawn within their errors; each replicate
    picks its own range. The shift-and-range part of the error is the larger of the
    analytic one and the replicates' standard deviation of ln a. ``rng`` seeds them.

    Besides the constant a, the local factor a(R) = σ(R)/F(R) is read on ``local_points``
    ratios from just above R = 1 to the top of both curves (``local_ratio``, ``local_ln_a``,
    ``local_ln_force``), with the replicates' standard deviation of ln(a_b(R)/a_b) at each R
    (``local_drift_sd``; NaN where fewer than 10 replicates reach R): NSIM's method error at a
    location is how far a(R) at its stiffening ratio lies from a
    (:func:`~nsim_theory.inference.method_error`).
    """
    k0 = reference.k0_pN_per_um
    kref = reference.k_nl_pN_per_um
    r_micro = kref / k0
    sig, r_macro = macro.stiffening()
    top = min(float(r_micro[-1]), float(r_macro[-1]))
    shift = macro.K0_Pa / k0
    base = dict(vertical_shift_per_um=shift)
    if not top > min_ratio * 1.2:
        return Calibration(False, "no_overlap", f"the curves stiffen to R = {r_micro[-1]:.3g} (micro) and "
                           f"{r_macro[-1]:.3g} (macro); a common nonlinear range needs R > {min_ratio * 1.2:.3g}",
                           **base)
    R = np.geomspace(min_ratio, top, grid_points)
    lnsig, F = curves_at_ratio(reference, macro, R)
    if np.any(F <= 0):
        return Calibration(False, "no_overlap", "the micro curve has no force above zero in the range", **base)
    lnF = np.log(F)
    lnR = np.log(R)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_macro = 1.0 / np.gradient(lnsig, lnR)
        s_micro = 1.0 / np.gradient(lnF, lnR)
    def pick(tol: float) -> tuple[int, int]:
        good = ((s_macro > min_exponent) & (s_micro > min_exponent)
                & (np.abs(s_macro - s_micro) <= tol * np.maximum(s_macro, s_micro)))
        return _longest_run(good, max_gap)

    best = pick(slope_tol)
    a_R = np.exp(lnsig - lnF)
    sel = np.zeros(R.size, dtype=bool)
    sel[best[0]:best[1]] = True
    extra = dict(ratio_grid=R, a_of_ratio=a_R, in_range=sel, **base)
    if sel.sum() < min_points:
        return Calibration(False, "no_shared_power_law",
                           f"only {int(sel.sum())} stiffening ratios where both curves share a power law "
                           f"(need {min_points}); loosen slope_tol or extend the data", **extra)
    la = np.log(a_R[sel])
    ln_a = float(la.mean())
    s_bar = float(np.mean(0.5 * (s_macro[sel] + s_micro[sel])))
    d_shift = math.hypot(macro.K0_err_Pa / macro.K0_Pa, reference.k0_err_pN_per_um / k0)
    d_ref = float(np.mean(reference.log_sem_at(F[sel]))) / s_bar
    alts = [ln_a]
    for fac in tolerance_factors:
        b = pick(slope_tol * fac)
        if b[1] - b[0] >= min_points:
            alts.append(float(np.mean(np.log(a_R[b[0]:b[1]]))))
    d_range = 0.5 * (max(alts) - min(alts))
    RL = local_grid(reference, macro, local_points) if local_points > 0 else np.empty(0)
    drifts: list[np.ndarray] = []
    boot_sd, n_used = math.nan, 0
    raw = np.asarray(macro.stress_raw_Pa, dtype=float)
    if n_boot > 0 and raw.size == macro.strain.size:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        res = np.log(raw) - np.log(macro.stress_Pa)
        res = res - res.mean()
        u = np.log(macro.strain)
        lam = macro.lam if math.isfinite(macro.lam) else _gcv_lambda(u, np.log(raw), np.log(macro.stress_Pa))
        opts = dict(min_ratio=min_ratio, min_exponent=min_exponent, slope_tol=slope_tol,
                    min_points=min_points, grid_points=grid_points, max_gap=max_gap,
                    tolerance_factors=(), n_boot=0, local_points=0)
        boots = []
        for _ in range(n_boot):
            s_star = macro.stress_Pa * np.exp(res[gen.integers(0, res.size, res.size)])
            try:
                m_star = macro_modulus(macro.strain, s_star, lam=lam)
            except DataError:
                continue
            k0_star = k0 + reference.k0_err_pN_per_um * gen.standard_normal()
            if not k0_star > 0:
                continue
            ref_star = replace(reference, k0_pN_per_um=float(k0_star))
            c = calibrate(ref_star, m_star, **opts)
            if c.success:
                boots.append(math.log(c.a_Pa_per_pN))
                if RL.size:
                    drifts.append(_local_ln_a(ref_star, m_star, RL) - boots[-1])
        n_used = len(boots)
        if n_used >= 10:
            boot_sd = float(np.std(boots, ddof=1))
    var_sr = (d_shift / s_bar) ** 2 + d_range ** 2
    if math.isfinite(boot_sd):
        var_sr = max(var_sr, boot_sd ** 2)
    ln_err = math.sqrt(float(np.var(la, ddof=1)) + d_ref ** 2 + var_sr)
    a = math.exp(ln_a)
    i0, i1 = best[0], best[1] - 1
    local: dict = {}
    if RL.size:
        ln_aL = _local_ln_a(reference, macro, RL)
        sd = np.full(RL.size, np.nan)
        if drifts:
            D = np.array(drifts)
            n_ok = np.sum(np.isfinite(D), axis=0)
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                sd = np.where(n_ok >= 10, np.nanstd(D, axis=0, ddof=1), np.nan)
        with np.errstate(divide="ignore"):
            ln_force = np.log(curves_at_ratio(reference, macro, RL)[1])
        local = dict(local_ratio=RL, local_ln_a=ln_aL, local_ln_force=ln_force, local_drift_sd=sd)
    return Calibration(True, "ok", f"a = {a:.4g} Pa/pN (±{100 * ln_err:.1f} %) over R = {R[i0]:.3g}..{R[i1]:.3g}",
                       a, a * ln_err, ln_err, stiffening_range=(float(R[i0]), float(R[i1])),
                       stress_range_Pa=(float(math.exp(lnsig[i0])), float(math.exp(lnsig[i1]))),
                       force_range_pN=(float(F[i0]), float(F[i1])),
                       exponent_macro=float(np.mean(s_macro[sel])), exponent_micro=float(np.mean(s_micro[sel])),
                       n_points=int(sel.sum()), ln_a_err_range=d_range, ln_a_err_boot=boot_sd,
                       n_boot=n_used, **extra, **local)
