"""Stress maps (Eq. 1), their decay with distance, and the master curve of Fig. 4d."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy import stats

from ..errors import DataError
from ..laws import Law
from ._calibration import Calibration
from ._method import MethodError, method_error
from ._reference import ReferenceCurve

__all__ = ["FLAGS", "StressMap", "infer_stress", "DecayFit", "fit_decay", "MasterCurve", "master_curve"]

#: Per-point flags: ``ok`` points carry a stress; every other flag says why not.
FLAGS: dict[str, str] = {
    "ok": "NSIM applies: k_lin exceeds k0 and lies inside the reference curve",
    "below_k0": "k_lin does not exceed the remote k0 within its error, or its interval reaches the "
                "reference's start (F_eff = 0 inside it): no stress told from zero, or compression; NSIM "
                "has no answer",
    "beyond_reference": "k_lin (with its error) exceeds the stiffest reference k_nl: F_eff would be "
                        "an extrapolation; record the reference to larger forces",
    "no_k_lin": "the location has no usable k_lin (its trace failed)",
}


@dataclass(frozen=True)
class StressMap:
    """Local stress σ = a F_eff at each location, with a two-sided interval on the input stress.

    Intervals are at ``confidence``. ``stress_low_Pa``/``stress_high_Pa`` (total) hold the stress
    in the gel; they combine two named parts. The measurement-and-calibration part
    (``stress_meas_low_Pa``/``stress_meas_high_Pa``) combines the k_lin error, the reference
    curve's uncertainty and the error of a: it is an interval on NSIM's exact value a·F_eff.
    The method part (``stress_method_low_Pa``/``stress_method_high_Pa``) is NSIM's own error at
    the point's stiffening ratio (:func:`~nsim_theory.inference.method_error`): how far the
    local a(R) over the R the point's k_lin can reach differs from the constant a. ``regime`` says
    where Eq. 1 is exact (``strong``) and where it is an estimate (``crossover``, ``weak``).
    Points whose ``flag`` is not ``ok`` have NaN in the F_eff and stress columns (the flag says why).
    """

    success: bool
    status: str
    message: str
    location_id: np.ndarray = field(repr=False)
    r_um: np.ndarray = field(repr=False)
    k_lin_pN_per_um: np.ndarray = field(repr=False)
    k_lin_err_pN_per_um: np.ndarray = field(repr=False)
    F_eff_pN: np.ndarray = field(repr=False)
    F_eff_low_pN: np.ndarray = field(repr=False)
    F_eff_high_pN: np.ndarray = field(repr=False)
    stress_Pa: np.ndarray = field(repr=False)
    stress_low_Pa: np.ndarray = field(repr=False)
    stress_high_Pa: np.ndarray = field(repr=False)
    flag: np.ndarray = field(repr=False)
    confidence: float = 0.95
    a_Pa_per_pN: float = math.nan
    a_err_Pa_per_pN: float = math.nan
    stress_meas_low_Pa: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    stress_meas_high_Pa: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    stress_method_low_Pa: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    stress_method_high_Pa: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    ratio: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)          # k_lin / k0
    regime: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=object), repr=False)
    a_local_Pa_per_pN: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)   # the data's a(R)
    a_theory_Pa_per_pN: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)  # the law's (--law)
    regime_theory: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=object), repr=False)
    method_extrapolated: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=bool), repr=False)
    method: MethodError | None = field(default=None, repr=False)

    @property
    def applies(self) -> np.ndarray:
        return self.flag == "ok"

    def columns(self) -> dict[str, np.ndarray]:
        """The map as CSV columns (names carry units)."""
        return {"location_id": self.location_id, "r_um": self.r_um,
                "k_lin_pN_per_um": self.k_lin_pN_per_um, "k_lin_err_pN_per_um": self.k_lin_err_pN_per_um,
                "ratio": self.ratio, "regime": self.regime,
                "F_eff_pN": self.F_eff_pN, "F_eff_low_pN": self.F_eff_low_pN, "F_eff_high_pN": self.F_eff_high_pN,
                "stress_Pa": self.stress_Pa, "stress_low_Pa": self.stress_low_Pa,
                "stress_high_Pa": self.stress_high_Pa, "stress_meas_low_Pa": self.stress_meas_low_Pa,
                "stress_meas_high_Pa": self.stress_meas_high_Pa, "stress_method_low_Pa": self.stress_method_low_Pa,
                "stress_method_high_Pa": self.stress_method_high_Pa, "a_local_Pa_per_pN": self.a_local_Pa_per_pN,
                "a_theory_Pa_per_pN": self.a_theory_Pa_per_pN, "regime_theory": self.regime_theory,
                "method_extrapolated": self.method_extrapolated, "applies": self.applies, "flag": self.flag}


def infer_stress(r_um: Sequence[float], k_lin_pN_per_um: Sequence[float],
                 k_lin_err_pN_per_um: Sequence[float], reference: ReferenceCurve,
                 calibration: Calibration, *, confidence: float = 0.95,
                 reference_systematic: float = 0.02,
                 location_id: Sequence[str] | None = None,
                 k_lin_windows: Sequence[np.ndarray] | None = None,
                 law: Law | str | None = None) -> StressMap:
    """NSIM at each location: F_eff with k_nl(F_eff) = k_lin, then σ = a F_eff (Eq. 1).

    The interval on σ has two named parts (:class:`StressMap`): the measurement-and-calibration
    part described below, and the method part of :func:`method_error` (from the calibration's a(R);
    with ``law`` the theory's a(R) is reported beside it, and used where the factor was given
    without curves).

    A point is ``below_k0`` unless k_lin − z·hypot(δ, δ0) > k0, with δ its own error and
    δ0 combining the error of k0 and the remote locations' heterogeneity (z for
    ``confidence``), and unless k_lin · exp(−z δ_ln) still lies above the reference's start
    (so every interval has a positive lower end, as a log-scale quantity needs); it is
    ``beyond_reference`` when k_lin · exp(z δ_ln) leaves the reference curve. δ_ln combines δ/k_lin, the reference's standard error at F_eff and
    ``reference_systematic`` (relative; the curve fit's smoothing bias, 1-3 % on
    synthetic traces).

    ``k_lin_windows``: per point, the k_lin of every window of its trace (rows: window /
    trace duration, k_lin, error; :attr:`TraceResult.k_lin_windows`). Given, the below_k0
    test uses the point's k_lin from the window k0 was taken from
    (``reference.k0_window_fraction``), so both carry the same window bias: the per-trace
    window of an unstressed trace is biased (+6 % / +12 % for ``powerlaw_buckling`` at
    0.2 % / 0.5 % noise) and such controls carried a stress against the pooled k0.
    """
    r = np.asarray(r_um, dtype=float)
    k = np.asarray(k_lin_pN_per_um, dtype=float)
    dk = np.asarray(k_lin_err_pN_per_um, dtype=float)
    if not (r.shape == k.shape == dk.shape and r.ndim == 1):
        raise DataError("r_um, k_lin_pN_per_um and k_lin_err_pN_per_um must be 1-D of equal length")
    if not calibration.success:
        raise DataError(f"the calibration failed ({calibration.status}: {calibration.message}); "
                        "pass a known factor with Calibration.given(a, a_err)", column="a_Pa_per_pN")
    if not 0 < confidence < 1:
        raise DataError(f"confidence must lie in (0, 1), got {confidence}")
    ids = np.array([str(i) for i in (location_id if location_id is not None else range(1, r.size + 1))],
                   dtype=object)
    z = float(stats.norm.ppf(0.5 + confidence / 2))
    n = r.size
    nan = np.full(n, np.nan)
    F, Flo, Fhi, S, Slo, Shi = (nan.copy() for _ in range(6))
    flag = np.full(n, "ok", dtype=object)
    usable = np.isfinite(k) & np.isfinite(dk) & (k > 0) & (dk >= 0)
    flag[~usable] = "no_k_lin"
    k0 = reference.k0_pN_per_um
    d0 = math.hypot(reference.k0_heterogeneity_pN_per_um, reference.k0_err_pN_per_um)
    a, la_err = calibration.a_Pa_per_pN, calibration.ln_a_err
    w0 = reference.k0_window_fraction
    for i in np.flatnonzero(usable):
        k_t, dk_t = k[i], dk[i]
        if k_lin_windows is not None and math.isfinite(w0):
            kw = np.asarray(k_lin_windows[i], dtype=float).reshape(-1, 3)
            if kw.shape[0]:
                j = int(np.argmin(np.abs(np.log(kw[:, 0] / w0))))
                if abs(math.log(kw[j, 0] / w0)) < 1e-6:
                    k_t, dk_t = float(kw[j, 1]), float(kw[j, 2])
        if not k_t - z * math.hypot(dk_t, d0) > k0:
            flag[i] = "below_k0"
            continue
        f_c = float(reference.invert(k[i]))
        if not math.isfinite(f_c):
            flag[i] = "beyond_reference"
            continue
        if f_c <= 0:          # k_lin above k0 but not above the curve's start
            flag[i] = "below_k0"
            continue
        dln = math.sqrt((dk[i] / k[i]) ** 2 + float(reference.log_sem_at(f_c)) ** 2
                        + reference_systematic ** 2)
        hi = float(reference.invert(k[i] * math.exp(z * dln)))
        if not math.isfinite(hi):
            flag[i] = "beyond_reference"
            continue
        lo = float(reference.invert(k[i] * math.exp(-z * dln)))
        if not lo > 0:
            # the interval of k_lin reaches the reference's start: F_eff = 0 is inside it, so the
            # stress is not told from zero at this confidence (and has no lower bound on a log scale)
            flag[i] = "below_k0"
            continue
        F[i], Flo[i], Fhi[i] = f_c, lo, hi
        S[i] = a * f_c
        Shi[i] = S[i] * math.exp(math.hypot(math.log(hi / f_c), z * la_err))
        Slo[i] = S[i] * math.exp(-math.hypot(math.log(f_c / lo), z * la_err))
    n_ok = int(np.sum(flag == "ok"))
    counts = {f: int(np.sum(flag == f)) for f in FLAGS if np.any(flag == f)}
    msg = f"{n_ok} of {n} locations carry a stress ({', '.join(f'{v} {k}' for k, v in counts.items())})"
    ok = flag == "ok"
    me = method_error(np.where(ok, k, np.nan), reference, calibration,
                      k_lin_err_pN_per_um=np.where(ok, dk, np.nan), confidence=confidence, law=law,
                      reference_systematic=reference_systematic)
    Tlo, Thi = me.total(S, Slo, Shi)
    Mlo = np.where(ok, S * np.exp(me.ln_low), np.nan)
    Mhi = np.where(ok, S * np.exp(me.ln_high), np.nan)
    def at_ok(v: np.ndarray, fill: object) -> np.ndarray:
        return np.where(ok, v, fill)
    if n_ok:
        msg += f"; {me.message}"
    return StressMap(n_ok > 0, "ok" if n_ok else "no_stress", msg, ids, r, k, dk, F, Flo, Fhi,
                     S, at_ok(Tlo, np.nan), at_ok(Thi, np.nan), flag, confidence, a, calibration.a_err_Pa_per_pN,
                     Slo, Shi, Mlo, Mhi, np.where(usable, k / k0, np.nan), at_ok(me.regime, ""), at_ok(me.a_local_Pa_per_pN, np.nan),
                     at_ok(me.a_theory_Pa_per_pN, np.nan), at_ok(me.regime_theory, ""),
                     at_ok(me.extrapolated, False), me)


@dataclass(frozen=True)
class DecayFit:
    """σ(r) ∝ r^(−p): the decay exponent p with a bootstrap interval (and a t-interval).

    ``ci`` is the interval to report: the bootstrap percentile interval where it is stable,
    else the t-interval (``ci_method`` says which, ``bootstrap_note`` why).
    """

    success: bool
    status: str
    message: str
    decay_exponent: float = math.nan           # p, positive for a decaying stress
    prefactor: float = math.nan                # σ at r = 1 um (same units as the input)
    ci: tuple[float, float] = (math.nan, math.nan)      # bootstrap percentile interval of p
    ci_t: tuple[float, float] = (math.nan, math.nan)    # classical OLS t-interval of p
    stderr: float = math.nan
    confidence: float = 0.95
    n_points: int = 0
    n_boot: int = 0
    n_boot_used: int = 0
    r_range_um: tuple[float, float] = (math.nan, math.nan)
    ci_method: str = "bootstrap"      # what ``ci`` is: "bootstrap", or "t" where the bootstrap was unstable
    ci_bootstrap: tuple[float, float] = (math.nan, math.nan)   # the percentile interval, as computed
    bootstrap_note: str = ""          # why the bootstrap was not used ("" when it was)

    def consistent_with(self, p: float, *, interval: str = "both") -> bool:
        """Whether a decay r^(−p) lies inside the interval: ``"both"`` (default) the reported
        ``ci`` and the t-interval, ``"bootstrap"`` the reported ``ci`` alone, ``"t"`` the t-interval.

        With ``"both"`` two exponents whose difference the t-interval resolves (it holds at most
        one of them) are never both consistent, whatever the resampling gave.
        """
        if interval not in ("both", "bootstrap", "t"):
            raise ValueError(f"interval must be 'both', 'bootstrap' or 't', got {interval!r}")
        inside = [self.ci if k == "bootstrap" else self.ci_t
                  for k in (("bootstrap", "t") if interval == "both" else (interval,))]
        return bool(all(lo <= p <= hi for lo, hi in inside))


def fit_decay(r_um: Sequence[float], stress: Sequence[float], *, log_err: Sequence[float] | None = None,
              n_boot: int = 4000, confidence: float = 0.95, max_width_ratio: float = 2.0,
              min_used: float = 0.9, rng: np.random.Generator | int | None = 0) -> DecayFit:
    """Least-squares fit of ln σ = ln A − p ln r, with a bootstrap interval for p.

    Each bootstrap replicate resamples the (r, σ) pairs with replacement and, when
    ``log_err`` (the 1-σ error of ln σ per point) is given, also redraws each ln σ
    within its error. Replicates with fewer than three distinct r are discarded (counted
    in ``n_boot_used``): through two points a line always fits, and through nearly
    coincident ones its slope is anything. Randomness only through ``rng`` (a Generator or a seed).

    The bootstrap interval is reported only where it is stable; otherwise ``ci`` is the OLS
    t-interval, ``ci_method`` is ``"t"`` and ``bootstrap_note`` says why. Unstable means: fewer
    than ``min_used`` of the replicates usable, an interval that misses the fitted p, or one
    more than ``max_width_ratio`` times as wide as the data allow: the wider of the t-interval
    and the interval of the OLS error with each point's ``log_err`` propagated, each error capped
    at the spread of ln σ (an error larger than the whole data's spread says nothing of its own
    size). The last is what a point with an absurd ``log_err`` does (an interval reaching zero
    gives ln 0): on 12 points with p = 1.669 and a t-interval [1.60, 1.74], one point with
    log_err = 176 made the bootstrap interval [-71.8, 76.6], which held both r⁻² and r⁻³.
    """
    r = np.asarray(r_um, dtype=float)
    s = np.asarray(stress, dtype=float)
    if r.shape != s.shape or r.ndim != 1:
        raise DataError("r_um and stress must be 1-D arrays of equal length")
    bad = ~(np.isfinite(r) & np.isfinite(s) & (r > 0) & (s > 0))
    if bad.any():
        raise DataError(f"{int(bad.sum())} point(s) with r <= 0, stress <= 0 or NaN; fit only points "
                        "where NSIM applies", row=int(np.argmax(bad)) + 1)
    n = r.size
    if n < 3 or np.unique(r).size < 3:
        return DecayFit(False, "too_few_points", f"{n} points ({np.unique(r).size} distinct r); "
                        "a decay fit with an interval needs at least 3", n_points=n)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    x, y = np.log(r), np.log(s)
    res = stats.linregress(x, y)
    p = -float(res.slope)
    tq = float(stats.t.ppf(0.5 + confidence / 2, n - 2))
    ci_t = (p - tq * res.stderr, p + tq * res.stderr)
    idx = gen.integers(0, n, size=(n_boot, n))
    xb, yb = x[idx], y[idx]
    if log_err is not None:
        e = np.asarray(log_err, dtype=float)
        if e.shape != r.shape or np.any(~np.isfinite(e)) or np.any(e < 0):
            raise DataError("log_err must be finite, >= 0, one per point")
        yb = yb + gen.standard_normal(yb.shape) * e[idx]
    xm = xb.mean(axis=1, keepdims=True)
    sxx = np.sum((xb - xm) ** 2, axis=1)
    xs = np.sort(xb, axis=1)
    distinct = 1 + np.sum(np.diff(xs, axis=1) > 1e-12 * max(float(np.ptp(x)), 1e-300), axis=1)
    used = (distinct >= 3) & (sxx > 1e-12 * max(float(np.var(x)), 1e-300) * n)
    slopes = np.sum((xb - xm) * (yb - yb.mean(axis=1, keepdims=True)), axis=1)[used] / sxx[used]
    alpha = (1 - confidence) / 2
    ci_t = (float(ci_t[0]), float(ci_t[1]))
    if slopes.size:
        lo, hi = (float(q) for q in np.quantile(-slopes, [alpha, 1 - alpha]))
    else:
        lo, hi = math.nan, math.nan
    width_t = ci_t[1] - ci_t[0]
    # the widest interval the data allow: the OLS error with each point's stated error added,
    # an error no larger than the spread of ln sigma itself (a larger one says nothing of its size)
    xc = x - x.mean()
    sxx0 = float(xc @ xc)
    e_cap = np.minimum(np.asarray(log_err, dtype=float), float(np.std(y))) if log_err is not None else np.zeros(n)
    se_stated = math.sqrt(float(res.stderr) ** 2 + float(np.sum(xc ** 2 * e_cap ** 2)) / sxx0 ** 2)
    # points without scatter leave both widths at rounding level: that level is the floor
    width_ref = max(width_t, 2 * tq * se_stated, 1e-12 * max(1.0, abs(p)))
    why = ""
    if n_boot <= 0:
        why = "no bootstrap replicates asked for"
    elif used.sum() < min_used * n_boot:
        why = f"only {int(used.sum())} of {n_boot} replicates usable"
    elif not lo <= p <= hi:
        why = f"its interval [{lo:.3f}, {hi:.3f}] misses the fitted p"
    elif hi - lo > max_width_ratio * width_ref:
        why = (f"its interval [{lo:.3f}, {hi:.3f}] is {(hi - lo) / width_ref:.3g} times as wide as the scatter "
               f"and the points' errors allow (limit {max_width_ratio:g})")
    if why:
        ci, method = ci_t, "t"
        text = (f"p = {p:.3f}, {confidence:.0%} t-interval [{ci_t[0]:.3f}, {ci_t[1]:.3f}] from {n} points "
                f"(bootstrap unstable: {why})")
    else:
        ci, method = (lo, hi), "bootstrap"
        text = (f"p = {p:.3f}, {confidence:.0%} bootstrap CI [{lo:.3f}, {hi:.3f}], "
                f"t-interval [{ci_t[0]:.3f}, {ci_t[1]:.3f}] from {n} points")
    return DecayFit(True, "ok", text, p, float(math.exp(res.intercept)), ci, ci_t, float(res.stderr),
                    confidence, n, n_boot, int(used.sum()), (float(r.min()), float(r.max())), method,
                    (lo, hi), why)


@dataclass(frozen=True)
class MasterCurve:
    """How well k_nl(F) at every location collapses onto the reference when plotted
    against F + F_eff (Fig. 4d): rms of ln k_nl − ln k_ref(F + F_eff) per curve, and the
    same without the shift (``baseline``)."""

    success: bool
    status: str
    message: str
    location_id: tuple[str, ...] = ()
    F_eff_pN: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    rms_log: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    baseline_rms_log: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    collapse_rms_log: float = math.nan
    baseline_collapse_rms_log: float = math.nan

    @property
    def improvement(self) -> float:
        """How many times smaller the scatter is after shifting (> 1: the shift collapses)."""
        return self.baseline_collapse_rms_log / self.collapse_rms_log


def master_curve(reference: ReferenceCurve, curves: Sequence[tuple[str, np.ndarray, np.ndarray, float]]
                 ) -> MasterCurve:
    """Collapse quality for curves ``(location_id, force_pN, k_nl_pN_per_um, F_eff_pN)``."""
    ids, fe, rms, base = [], [], [], []
    allr, allb = [], []
    for lid, f, kk, F_eff in curves:
        f = np.asarray(f, dtype=float)
        kk = np.asarray(kk, dtype=float)
        if not math.isfinite(F_eff):
            continue
        ref_shift = reference.k_nl(f + F_eff)
        ref_plain = reference.k_nl(f)
        m1, m0 = np.isfinite(ref_shift) & (kk > 0), np.isfinite(ref_plain) & (kk > 0)
        if m1.sum() < 3 or m0.sum() < 3:
            continue
        d1 = np.log(kk[m1]) - np.log(ref_shift[m1])
        d0 = np.log(kk[m0]) - np.log(ref_plain[m0])
        ids.append(str(lid)); fe.append(F_eff)
        rms.append(float(np.sqrt(np.mean(d1 ** 2)))); base.append(float(np.sqrt(np.mean(d0 ** 2))))
        allr.append(d1); allb.append(d0)
    if not ids:
        return MasterCurve(False, "no_curves", "no location curve overlaps the reference after shifting")
    c = float(np.sqrt(np.mean(np.concatenate(allr) ** 2)))
    b = float(np.sqrt(np.mean(np.concatenate(allb) ** 2)))
    return MasterCurve(True, "ok", f"{len(ids)} curves: rms ln-deviation {c:.3f} after shifting by F_eff, "
                       f"{b:.3f} before", tuple(ids), np.array(fe), np.array(rms), np.array(base), c, b)
