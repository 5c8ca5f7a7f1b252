"""Optical-tweezer traces to force-displacement curves (SI §1.1).

A piezo stage moves at ``v_stage``; the quadrant photodiode (QPD) reads the
laser-bead distance as a voltage V(t). From a fit of V: D = βV, x = v t − D, F = k D,

    k_nl = dF/dx = k β V'(t) / (v − β V'(t)),     k_lin = k_nl(t = 0).

Models of V(t): ``"quadratic"`` is the paper's V = a t² + b t with k_lin from b.
``"odd"`` (default) uses that the probe response is odd, F(−x) = −F(x) (the stiffness
cannot depend on the sign of the force), hence so is V(t): a sum of odd Chebyshev
polynomials in t/T, the number of terms chosen by BIC, for the whole curve; and k_lin
from odd polynomials b t + c t³ + e t⁵ on a window [0, w] grown by Lepski's rule, whose
error adds the bias estimated from the drift between windows. (A quadratic term has no place in
an odd response; on synthetic data it biases k_lin by many of its standard errors.)
``"polynomial"``: t, t², ... t^d by BIC, k_lin from the same windowed odd quintics.
``"spline"`` (default): a smoothing spline (GCV) through bin means of V(t), mirrored
to an odd function so t = 0 is an interior point, for the curve; k_lin from the
windowed odd quintics. On synthetic traces it follows k_nl(F) to 1-3 %, where global
polynomials of degree 15 still miss by up to 25 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from numpy.polynomial import chebyshev as C
from scipy.interpolate import make_smoothing_spline

from ..errors import DataError

__all__ = ["TraceSetup", "TraceResult", "TRACE_STATUS", "fit_trace", "process_traces"]

#: Every status a trace can get, with what it means.
TRACE_STATUS: dict[str, str] = {
    "ok": "trace fitted; curve and k_lin usable",
    "too_short": "too few valid samples to fit",
    "nan": "too many NaN samples",
    "saturated": "the QPD voltage clips at the detector's limit",
    "non_monotonic": "force or bead displacement does not increase along the trace",
    "poor_fit": "the polynomial fit explains too little of the signal",
    "unreadable": "the trace file could not be read",
    "missing": "no trace with this id",
}


@dataclass(frozen=True)
class TraceSetup:
    """Instrument constants of one trace (units in the names)."""

    stage_speed_um_per_s: float
    beta_um_per_V: float
    trap_stiffness_pN_per_um: float
    saturation_V: float | None = None

    def __post_init__(self) -> None:
        for name in ("stage_speed_um_per_s", "beta_um_per_V", "trap_stiffness_pN_per_um"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise DataError(f"{name} must be a positive finite number, got {v!r}", column=name)
        if self.saturation_V is not None and not self.saturation_V > 0:
            raise DataError(f"saturation_V must be > 0, got {self.saturation_V!r}", column="saturation_V")


@dataclass(frozen=True)
class TraceResult:
    """One trace turned into a force-displacement curve, or why it could not be."""

    trace_id: str
    success: bool
    status: str
    message: str
    n_points: int = 0
    n_nan: int = 0
    degree: int = 0
    model: str = ""
    coefficients: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)  # of the basis in t/T
    r2: float = math.nan
    residual_rms_V: float = math.nan
    k_lin_pN_per_um: float = math.nan
    k_lin_err_pN_per_um: float = math.nan
    k_lin_window_s: float = math.nan
    force_max_pN: float = math.nan
    # k_lin from every window of the Lepski sequence: rows (window / trace duration, k_lin, error)
    k_lin_windows: np.ndarray = field(default_factory=lambda: np.empty((0, 3)), repr=False)
    # the fitted curve on a regular time grid
    time_s: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    displacement_um: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    force_pN: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    k_nl_pN_per_um: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)

    def k_nl_at(self, force_pN: np.ndarray) -> np.ndarray:
        """k_nl at the given forces (NaN outside the trace's force range)."""
        f = np.asarray(force_pN, dtype=float)
        if not self.success:
            return np.full(f.shape, np.nan)
        return np.interp(f, self.force_pN, self.k_nl_pN_per_um, left=np.nan, right=np.nan)


def _fail(trace_id: str, status: str, message: str, **kw) -> TraceResult:
    return TraceResult(trace_id, False, status, message, **kw)


def _basis(tau: np.ndarray, model: str, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Design matrix in tau = t/T and each column's derivative at tau = 0."""
    if model == "odd":   # T_1, T_3, ...: odd and well conditioned on [0, 1]
        X = np.stack([C.chebval(tau, np.eye(2 * j + 2)[2 * j + 1]) for j in range(m)], axis=1)
        g = np.array([(2 * j + 1) * (-1) ** j for j in range(m)], dtype=float)
    else:                # tau, tau^2, ...
        X = np.stack([tau ** j for j in range(1, m + 1)], axis=1)
        g = np.zeros(m)
        g[0] = 1.0
    return X, g


def _fit(t: np.ndarray, v: np.ndarray, T: float, model: str, m: int, offset: bool):
    """Least squares of V on the basis: (coef, rss, dV/dt at 0, its standard error)."""
    X, g = _basis(t / T, model, m)
    if offset:
        X = np.column_stack([np.ones_like(t), X])
        g = np.concatenate([[0.0], g])
    coef, *_ = np.linalg.lstsq(X, v, rcond=None)
    resid = v - X @ coef
    rss = float(resid @ resid)
    dof = max(len(v) - X.shape[1], 1)
    try:
        cov = np.linalg.inv(X.T @ X) * rss / dof
    except np.linalg.LinAlgError:
        cov = np.full((X.shape[1],) * 2, np.inf)
    g = g / T
    return coef, rss, float(g @ coef), math.sqrt(max(float(g @ cov @ g), 0.0))


def _window_slope(t: np.ndarray, v: np.ndarray, T: float, offset: bool, *, kappa: float = 2.0,
                  terms: int = 3, n_windows: int = 14, first: float = 0.03, min_points: int = 20,
                  max_outliers: int = 1):
    """dV/dt at t = 0 from odd polynomials b t + c t³ + e t⁵ on growing windows [0, w] (Lepski's rule).

    The window grows while the new estimate agrees with every smaller window's within
    ``kappa`` times that window's error; the chosen estimate's error adds the drift from
    the previous window scaled to a bias ~ w^(2·terms) (the first neglected odd term).
    Returns (slope, error, window_s, [(slope, error, window_s) for every window]).

    Why odd quintics and ``kappa`` = 2: on 672 synthetic traces (4 laws, stiffening ratios
    1-20, QPD noise 0.2 % and 0.5 %) they give a median relative k_lin error of 0.9 % / 1.9 %,
    and |k_lin − truth| > 1.96 errors in 5.7 % / 7.1 % of the traces (a normal error would
    give 5 %); odd cubics with ``kappa`` = 1 stop at small windows by chance, with 5.5 % / 14 %.

    ``max_outliers`` = 1: the gross-failure check of :func:`lepski` (a plain stop caused by
    one outlying window is overruled when leaving that window out reaches two or more
    windows further). On the 288 stressed near-cell traces of the documented coverage
    run (4 laws × 2 noise levels × 3 seeds, 2-20 k0), without -> with the check: median
    reported relative error of k_lin 0.55 % / 1.21 % -> 0.37 % / 0.71 % at 0.2 % / 0.5 % noise,
    the largest 31 % / 78 % -> 11 % / 25 %, |k_lin − truth| > 1.96 errors in 13.2 % / 10.4 % ->
    12.5 % / 11.8 %.
    """
    ests = []
    for w in np.geomspace(first, 1.0, n_windows) * T:
        m = t <= w
        if m.sum() < min_points:
            continue
        _, _, b, eb = _fit(t[m], v[m], w, "odd", terms, offset)
        ests.append((b, eb, w))
    if not ests:
        _, _, b, eb = _fit(t, v, T, "odd", terms, offset)
        return b, eb, T, [(b, eb, T)]
    b, eb, w = lepski(ests, kappa=kappa, bias_order=2 * terms, max_outliers=max_outliers)
    return b, eb, w, ests


def lepski(ests, *, kappa: float = 2.0, bias_order: int = 6,
           max_outliers: int = 0) -> tuple[float, float, float]:
    """Lepski's rule on estimates ``(value, error, window)`` of growing windows.

    The largest window whose value agrees with every smaller window's within ``kappa``
    times that window's error; its error adds the drift from the previous window scaled
    to a bias ~ w^bias_order. Returns (value, error, window).

    ``max_outliers`` (0 or 1): a check for gross failure. With the all-pairs test a single
    window off by more than ``kappa`` errors, typically one of the smallest and noisiest,
    blocks every larger window, and the drift from it inflates the error (on synthetic traces
    at 0.5 % noise, 14-18 k0, the plain rule can stop at the 2nd window with k_lin errors of
    20-80 % while the larger windows agree to 1 %, and the points get flagged
    ``beyond_reference``). So the rule is rerun with each window left out in turn (out of
    the comparisons and the drift). A real bias grows with the window (~w^bias_order, a
    factor rho^bias_order per window) and conflicts with several precise smaller windows,
    so leaving one out can delay a bias-driven stop by one window; that is
    indistinguishable from noise and the plain rule's choice is kept. Only when leaving a
    window out reaches at least two windows further is the plain stop a false alarm, and
    the largest such choice is taken.
    """
    i0 = _lepski_index(ests, kappa)
    best = _lepski_at(ests, i0, bias_order)
    if max_outliers >= 1:
        reach = i0
        for x in range(min(i0 + 2, len(ests))):   # a window up to the stop, or the one that tripped it
            rest = ests[:x] + ests[x + 1:]
            q = _lepski_index(rest, kappa)
            orig = q + (1 if q >= x else 0)  # its index in the full sequence
            if orig >= i0 + 2 and orig > reach:
                reach, best = orig, _lepski_at(rest, q, bias_order)
    return best


def _lepski_index(ests, kappa: float) -> int:
    q = 0
    for j in range(1, len(ests)):
        if all(abs(ests[j][0] - ests[p][0]) <= kappa * ests[p][1] for p in range(j)):
            q = j
        else:
            break
    return q


def _lepski_at(ests, q: int, bias_order: int) -> tuple[float, float, float]:
    b, eb, w = ests[q]
    if q > 0:
        rho = ests[q][2] / ests[q - 1][2]
        eb = math.hypot(eb, (b - ests[q - 1][0]) / (1 - rho ** (-bias_order)))
    return float(b), float(eb), float(w)


def fit_trace(time_s: np.ndarray, voltage_V: np.ndarray, setup: TraceSetup, *,
              trace_id: str = "trace", model: str = "spline", degree: int | str = "auto",
              max_terms: int = 8, n_bins: int = 250, fit_offset: bool = False, min_points: int = 30,
              max_nan_fraction: float = 0.1, min_r2: float = 0.95,
              grid_points: int = 200) -> TraceResult:
    """Fit one QPD trace and derive F(x), k_nl(F) and k_lin (SI §1.1).

    Parameters
    ----------
    time_s, voltage_V
        The raw trace; NaN samples are dropped (status ``nan`` if more than
        ``max_nan_fraction`` of them). Time is shifted to start at 0.
    model
        ``"spline"`` (default), ``"odd"``, ``"quadratic"`` (the paper) or ``"polynomial"``;
        see the module.
    degree
        ``"auto"`` (BIC over up to ``max_terms`` terms) or the polynomial degree.
    fit_offset
        Subtract a constant QPD offset, fitted on the first 5 % of the trace
        (the paper assumes V(0) = 0).
    n_bins
        The spline model smooths bin means of the trace (fast; noise averages out).

    Returns
    -------
    TraceResult
        A trace that cannot be used is data (``success=False`` with a status of
        :data:`TRACE_STATUS`), not an exception.
    """
    if model not in ("spline", "odd", "quadratic", "polynomial"):
        raise DataError(f"model must be 'spline', 'odd', 'quadratic' or 'polynomial', got {model!r}")
    t = np.asarray(time_s, dtype=float).ravel()
    v = np.asarray(voltage_V, dtype=float).ravel()
    if t.shape != v.shape:
        raise DataError(f"time_s has {t.size} samples but voltage_V has {v.size}", column="voltage_V")
    n_total = t.size
    bad = ~(np.isfinite(t) & np.isfinite(v))
    n_nan = int(bad.sum())
    if n_total and n_nan / n_total > max_nan_fraction:
        return _fail(trace_id, "nan", f"{n_nan} of {n_total} samples are NaN "
                     f"(more than {max_nan_fraction:.0%})", n_points=n_total - n_nan, n_nan=n_nan)
    t, v = t[~bad], v[~bad]
    n = t.size
    if n < min_points:
        return _fail(trace_id, "too_short", f"{n} valid samples; at least {min_points} needed",
                     n_points=n, n_nan=n_nan)
    if np.any(np.diff(t) <= 0):
        raise DataError("time_s must increase strictly", column="time_s")
    amax = float(np.max(np.abs(v)))
    if setup.saturation_V is not None and amax >= setup.saturation_V:
        k = int(np.sum(np.abs(v) >= setup.saturation_V))
        return _fail(trace_id, "saturated", f"{k} samples at or beyond the detector limit "
                     f"{setup.saturation_V:g} V", n_points=n, n_nan=n_nan)
    at_max = int(np.sum(np.abs(v) >= amax * (1 - 1e-12)))
    if amax > 0 and at_max >= max(5, int(0.02 * n)):
        return _fail(trace_id, "saturated", f"{at_max} samples sit exactly at the extreme "
                     f"|V| = {amax:g} V (the detector clips)", n_points=n, n_nan=n_nan)
    t = t - t[0]
    T = float(t[-1])
    if fit_offset:
        v = v - _fit(t[: max(min_points, n // 20)], v[: max(min_points, n // 20)],
                     float(t[max(min_points, n // 20) - 1]), "odd", 2, True)[0][0]
    if model == "spline":
        nb = min(n_bins, n)
        e = np.linspace(0, n, nb + 1).astype(int)
        tb = np.add.reduceat(t, e[:-1]) / np.diff(e)
        vb = np.add.reduceat(v, e[:-1]) / np.diff(e)
        spl = make_smoothing_spline(np.concatenate([-tb[::-1], tb]), np.concatenate([-vb[::-1], vb]))
        rss = float(np.sum((v - spl(t)) ** 2))
        coef, d, m, b_glob, eb_glob = np.empty(0), 3, 0, float(spl.derivative()(0.0)), math.nan
    else:
        if model == "quadratic":
            candidates = [2]
        elif degree == "auto":
            candidates = list(range(1, max_terms + 1))
        else:
            d_req = int(degree)
            if d_req < 1:
                raise DataError(f"degree must be >= 1 or 'auto', got {degree!r}")
            candidates = [d_req if model == "polynomial" else (d_req + 1) // 2]
        best = None
        for m in candidates:
            if m + 2 > n:
                break
            fit = _fit(t, v, T, model, m, False)
            bic = n * math.log(max(fit[1], 1e-300) / n) + m * math.log(n)
            if best is None or bic < best[0]:
                best = (bic, m, fit)
        _, m, (coef, rss, b_glob, eb_glob) = best
        d = 2 * m - 1 if model == "odd" else m
    tss = float(np.sum((v - v.mean()) ** 2))
    r2 = 1 - rss / tss if tss > 0 else math.nan
    rms = math.sqrt(rss / n)
    base = dict(n_points=n, n_nan=n_nan, degree=d, model=model, coefficients=coef, r2=r2,
                residual_rms_V=rms)
    if not (r2 >= min_r2):
        return _fail(trace_id, "poor_fit", f"R^2 = {r2:.3g} < {min_r2} for a degree-{d} fit", **base)
    # rupture or slip in the raw data: bin means must not fall back by more than noise allows
    nb = min(20, n // 5)
    edges = np.linspace(0, n, nb + 1).astype(int)
    means = np.array([v[a:b].mean() for a, b in zip(edges[:-1], edges[1:])])
    tol = 5 * math.sqrt(2) * rms / math.sqrt(max(n // nb, 1))
    drop = np.maximum.accumulate(means) - means
    if np.any(drop > tol):
        i = int(np.argmax(drop > tol))
        return _fail(trace_id, "non_monotonic", f"the voltage falls back by {drop[i]:.3g} V near "
                     f"t = {t[edges[i]]:.3g} s (rupture or slip)", **base)
    tg = np.linspace(0.0, T, grid_points)
    if model == "spline":
        V, dV = spl(tg), spl.derivative()(tg)
    else:
        Xg, _ = _basis(tg / T, model, m)
        V = Xg @ coef
        dV = np.gradient(Xg, tg, axis=0, edge_order=2) @ coef
    vs, beta, k = setup.stage_speed_um_per_s, setup.beta_um_per_V, setup.trap_stiffness_pN_per_um
    if np.any(dV <= 0):
        i = int(np.argmax(dV <= 0))
        return _fail(trace_id, "non_monotonic", f"the fitted force stops increasing at t = {tg[i]:.3g} s",
                     **base)
    if np.any(beta * dV >= vs):
        i = int(np.argmax(beta * dV >= vs))
        return _fail(trace_id, "non_monotonic", f"the bead would move faster than the stage at "
                     f"t = {tg[i]:.3g} s (beta*dV/dt >= v_stage): check beta and the stage speed", **base)
    D = beta * V
    x = vs * tg - D
    F = k * D
    knl = k * beta * dV / (vs - beta * dV)
    kwin = np.empty((0, 3))
    if model == "quadratic":     # the paper: k_lin from b of V = a t^2 + b t
        b, eb, w = b_glob, eb_glob, T
    else:
        b, eb, w, ests = _window_slope(t, v, T, False)
        rows = [(ww / T, k * beta * bb / (vs - beta * bb), abs(k * beta * vs / (vs - beta * bb) ** 2) * ee)
                for bb, ee, ww in ests if 0 < beta * bb < vs]
        kwin = np.array(rows, dtype=float).reshape(-1, 3)
    if not 0 < beta * b < vs:
        return _fail(trace_id, "non_monotonic", f"the initial slope dV/dt = {b:.3g} V/s gives no "
                     "positive k_lin (needs 0 < beta*dV/dt < v_stage)", **base)
    klin = k * beta * b / (vs - beta * b)
    klin_err = abs(k * beta * vs / (vs - beta * b) ** 2) * eb
    return TraceResult(trace_id, True, "ok", f"{model} fit of degree {d}, R^2 = {r2:.5f}; k_lin from "
                       f"the first {w:.3g} s", **base, k_lin_pN_per_um=float(klin),
                       k_lin_err_pN_per_um=float(klin_err), k_lin_window_s=float(w),
                       k_lin_windows=kwin, force_max_pN=float(F[-1]), time_s=tg, displacement_um=x, force_pN=F,
                       k_nl_pN_per_um=knl)


def process_traces(traces: Mapping[str, tuple[np.ndarray, np.ndarray]],
                   setups: Mapping[str, TraceSetup], **options) -> dict[str, TraceResult]:
    """Fit every trace; a trace that cannot be used gets a status, never stops the others.

    ``traces`` maps id -> (time_s, voltage_V); ``setups`` maps id -> :class:`TraceSetup`.
    Options are those of :func:`fit_trace`.
    """
    out: dict[str, TraceResult] = {}
    for tid, setup in setups.items():
        if tid not in traces:
            out[tid] = _fail(tid, "missing", f"no trace {tid!r} among the {len(traces)} read")
            continue
        t, v = traces[tid]
        out[tid] = fit_trace(t, v, setup, trace_id=tid, **options)
    return out
