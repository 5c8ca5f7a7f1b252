"""Optical-tweezer traces to force-displacement curves (SI §1.1).

A piezo stage moves at ``v_stage``; the quadrant photodiode (QPD) reads the
laser-bead distance as a voltage V(t). From a fit of V: D = βV, x = v t − D, F = k D,

    k_nl = dF/dx = k β V'(t) / (v − β V'(t)),     k_lin = k_nl(t = 0).

First the trace is brought to the form these equations assume (``_conditioning``): the
sign of V, a stretch at rest before and after the pull and a constant QPD offset are
found and removed, each reported as a note on the trace.

Models of V(t) for the curve: ``"spline"`` (default): a smoothing spline (GCV) through bin
means of V(t), mirrored to an odd function so t = 0 is an interior point (on synthetic
traces it follows k_nl(F) to 1-3 %, where global polynomials of degree 15 still miss by up
to 25 %). ``"quadratic"`` is the paper's V = a t² + b t. ``"odd"`` uses
that the probe response is odd, F(−x) = −F(x) (the stiffness cannot depend on the sign of
the force), hence so is V(t): a sum of odd Chebyshev polynomials in t/T, the number of
terms chosen by BIC. ``"polynomial"``: t, t², ... t^d by BIC. With every model k_lin comes
from the windowed odd fits of ``_slope`` (the quadratic's own b is biased on a stiffening
trace, an odd response having no t² term; where it differs from the initial slope by more than
2 errors, a note says so). A model is checked against the spline:
where its residuals are larger by more than ``max_rms_ratio`` it does not describe the
trace, and the trace says so (``poor_fit``), or is fitted with ``fallback`` when one is given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
from numpy.polynomial import chebyshev as C
from scipy.interpolate import make_smoothing_spline

from ..errors import DataError
from ._conditioning import condition_trace
from ._slope import initial_slope

__all__ = ["TraceSetup", "TraceResult", "TRACE_STATUS", "fit_trace", "process_traces"]

#: Every status a trace can get, with what it means.
TRACE_STATUS: dict[str, str] = {
    "ok": "trace fitted; curve and k_lin usable",
    "too_short": "too few valid samples to fit",
    "nan": "too many NaN samples",
    "saturated": "the QPD voltage clips at the detector's limit",
    "non_monotonic": "force or bead displacement does not increase along the trace",
    "poor_fit": "the model does not describe the trace (too little of the signal explained, residuals "
                "well above a smoothing spline's, or a fitted curve that turns back where the data rise)",
    "k_lin_unresolved": "the initial bead speed reaches the stage speed: k_lin is beyond what this trap "
                        "resolves (or beta and the stage speed are too large)",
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
    slope_V_per_s: float = math.nan       # dV/dt at the start of the pull, which k_lin comes from
    slope_err_V_per_s: float = math.nan
    force_max_pN: float = math.nan
    # what was done to the trace before fitting (polarity, rest segments, offset, a cut curve)
    notes: tuple[str, ...] = ()
    start_s: float = 0.0          # where the pull starts in the file's time
    offset_V: float = 0.0         # the QPD offset removed
    inverted: bool = False        # V was multiplied by -1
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

MODELS = ("spline", "odd", "quadratic", "polynomial")


def _spline(t: np.ndarray, v: np.ndarray, n_bins: int):
    """GCV smoothing spline through bin means of V(t), mirrored to an odd function."""
    n = t.size
    nb = min(n_bins, n)
    e = np.linspace(0, n, nb + 1).astype(int)
    tb = np.add.reduceat(t, e[:-1]) / np.diff(e)
    vb = np.add.reduceat(v, e[:-1]) / np.diff(e)
    return make_smoothing_spline(np.concatenate([-tb[::-1], tb]), np.concatenate([-vb[::-1], vb]))


def _curve_model(t: np.ndarray, v: np.ndarray, T: float, model: str, degree, max_terms: int, n_bins: int):
    """The fitted V(t) of ``model``: (V on a grid, dV/dt on it, rss, degree, coefficients, b at 0, its error)."""
    n = t.size
    if model == "spline":
        spl = _spline(t, v, n_bins)
        rss = float(np.sum((v - spl(t)) ** 2))
        return (lambda tg: (spl(tg), spl.derivative()(tg))), rss, 3, np.empty(0), \
            float(spl.derivative()(0.0)), math.nan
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

    def curve(tg):
        Xg, _ = _basis(tg / T, model, m)
        return Xg @ coef, np.gradient(Xg, tg, axis=0, edge_order=2) @ coef
    return curve, rss, 2 * m - 1 if model == "odd" else m, coef, b_glob, eb_glob


def fit_trace(time_s: np.ndarray, voltage_V: np.ndarray, setup: TraceSetup, *,
              trace_id: str = "trace", model: str = "spline", degree: int | str = "auto",
              max_terms: int = 8, n_bins: int = 250, fit_offset: bool = False, condition: bool = True,
              fallback: str | None = None, max_rms_ratio: float = 1.25, min_points: int = 30,
              max_nan_fraction: float = 0.1, min_r2: float = 0.95, cut_after: float = 0.5,
              grid_points: int = 200) -> TraceResult:
    """Fit one QPD trace and derive F(x), k_nl(F) and k_lin (SI §1.1).

    Parameters
    ----------
    time_s, voltage_V
        The raw trace; NaN samples are dropped (status ``nan`` if more than
        ``max_nan_fraction`` of them).
    condition
        Find and remove inverted polarity, rest before and after the pull and a constant
        QPD offset (``_conditioning``; each reported in :attr:`TraceResult.notes`). Without
        it the trace must start the pull at its first sample with V = 0 and V rising.
    model
        ``"spline"`` (default), ``"odd"``, ``"quadratic"`` (the paper) or ``"polynomial"``;
        see the module.
    fallback
        A model to fit with where ``model`` does not describe the trace (``None``: such a
        trace gets ``poor_fit`` with the reason).
    max_rms_ratio
        A model other than the spline describes the trace when its residual rms is at most
        this many times the spline's.
    degree
        ``"auto"`` (BIC over up to ``max_terms`` terms) or the polynomial degree.
    fit_offset
        Keep a free constant in the k_lin fits even where no offset or rest was found.
    cut_after
        A fitted curve whose V stops rising after this fraction of the trace is cut there, with
        a note; earlier, the trace fails. One whose bead speed reaches the stage speed is cut
        there wherever that happens after its first points (common where k_nl ≫ k_trap: βV' is
        then within noise of v), with a note.
    n_bins
        The spline model smooths bin means of the trace (fast; noise averages out).

    Returns
    -------
    TraceResult
        A trace that cannot be used is data (``success=False`` with a status of
        :data:`TRACE_STATUS`), not an exception.
    """
    if model not in MODELS or (fallback is not None and fallback not in MODELS):
        raise DataError(f"model and fallback must be one of {', '.join(map(repr, MODELS))}, got {model!r} "
                        f"and {fallback!r}")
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
    notes: list[str] = []
    start, offset, inverted, offset_free = float(t[0]), 0.0, False, bool(fit_offset)
    t_first = float(t[0])
    if condition:
        c = condition_trace(t, v)
        t, v, start, offset, inverted = c.time_s, c.voltage_V, c.start_s, c.offset_V, c.inverted
        notes += c.notes
        offset_free = offset_free or c.fit_offset
        n = t.size
        if n < min_points:
            return _fail(trace_id, "too_short", f"{n} samples in the pull once the rest segments are removed; "
                         f"at least {min_points} needed", n_points=n, n_nan=n_nan, notes=tuple(notes),
                         start_s=start, offset_V=offset, inverted=inverted)
    else:
        t = t - t[0]
    T = float(t[-1])
    slope = initial_slope(t, v, T, offset=offset_free)
    if offset_free and condition and c.rest_before and slope.slope > 0:
        # after a rest the constant of the odd fit at the k_lin window is what is left of the start's
        # error: V = b (t - e) reads as -b e, so the start moves by e = -constant / b
        shift = -slope.intercept_V / slope.slope
        if 0 < abs(shift) < 0.1 * T and np.sum(t >= shift) >= min_points:
            keep = t >= shift
            t, v, start = t[keep] - shift, v[keep], start + shift
            n, T = t.size, float(t[-1])
            slope = initial_slope(t, v, T, offset=True)
            notes = [f"rest before the pull removed: the first {start - t_first:.3g} s (the pull starts at "
                     f"t = {start:.4g} s)" if x.startswith("rest before") else x for x in notes]
    elif offset_free:
        # the constant of the odd fit at the k_lin window: what is left of the offset, removed so
        # the curve models see V(0) = 0
        v = v - slope.intercept_V
        offset += slope.intercept_V
    used = model
    curve, rss, d, coef, b_glob, eb_glob = _curve_model(t, v, T, model, degree, max_terms, n_bins)
    tss = float(np.sum((v - v.mean()) ** 2))
    base = dict(n_points=n, n_nan=n_nan, notes=tuple(notes), start_s=start, offset_V=offset, inverted=inverted)

    def describe() -> str | None:
        """Why the model ``used`` does not describe the trace, or None."""
        r2_ = 1 - rss / tss if tss > 0 else math.nan
        if not (r2_ >= min_r2):
            return f"R^2 = {r2_:.3g} < {min_r2} for a {used} fit of degree {d}"
        if used != "spline":
            rss_s = float(np.sum((v - _spline(t, v, n_bins)(t)) ** 2))
            ratio = math.sqrt(rss / rss_s) if rss_s > 0 else math.inf
            if ratio > max_rms_ratio:
                return (f"the {used} model (degree {d}) does not describe this trace: its residual rms is "
                        f"{ratio:.3g} times a smoothing spline's (limit {max_rms_ratio:g}); the trace stiffens "
                        "more than the model allows")
        return None

    why = describe()
    if why is not None and fallback is not None and fallback != model:
        notes.append(f"{why}; fitted with the fallback model {fallback!r}")
        used = fallback
        curve, rss, d, coef, b_glob, eb_glob = _curve_model(t, v, T, used, degree, max_terms, n_bins)
        base["notes"] = tuple(notes)
        why = describe()
    r2 = 1 - rss / tss if tss > 0 else math.nan
    rms = math.sqrt(rss / n)
    base.update(degree=d, model=used, coefficients=coef, r2=r2, residual_rms_V=rms)
    if why is not None:
        hint = "" if used == "spline" else " (--model spline, or a fallback model, describes any smooth pull)"
        return _fail(trace_id, "poor_fit", why + hint, **base)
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
    V, dV = curve(tg)
    vs, beta, k = setup.stage_speed_um_per_s, setup.beta_um_per_V, setup.trap_stiffness_pN_per_um
    wrong = (dV <= 0) | (beta * dV >= vs)
    if np.any(wrong):
        i = int(np.argmax(wrong))
        fast = bool(beta * dV[i] >= vs)
        if i >= 3 and (fast or i >= cut_after * grid_points):
            notes.append(f"the fitted curve is cut at t = {tg[i]:.4g} s of {T:.4g} s, where "
                         + ("the fitted bead speed beta*dV/dt reaches the stage speed (k_nl beyond what the "
                            "trace resolves, or beta and the stage speed too large)" if fast
                            else f"the fitted V stops rising (a {used} fit's end)"))
            base["notes"] = tuple(notes)
            tg, V, dV = tg[:i], V[:i], dV[:i]
        elif fast:
            return _fail(trace_id, "k_lin_unresolved", f"the fitted bead speed beta*dV/dt = {beta * dV[i]:.4g} "
                         f"um/s reaches the stage speed {vs:g} um/s at the start of the pull: k_lin is beyond what "
                         "this trap resolves (k_lin >> k_trap), or beta and the stage speed are too large", **base)
        elif used != "spline":
            return _fail(trace_id, "poor_fit", f"the {used} fit (degree {d}) turns back at t = {tg[i]:.3g} s "
                         "where the data rise (--model spline, or a fallback model, follows the data)", **base)
        else:
            return _fail(trace_id, "non_monotonic", f"the fitted force stops increasing at t = {tg[i]:.3g} s",
                         **base)
    D = beta * V
    x = vs * tg - D
    F = k * D
    knl = k * beta * dV / (vs - beta * dV)
    b, eb, w = slope.slope, slope.error, slope.window_s
    rows = [(ww / T, k * beta * bb / (vs - beta * bb), abs(k * beta * vs / (vs - beta * bb) ** 2) * ee)
            for ww, bb, ee, _, _ in slope.windows if 0 < beta * bb < vs]
    kwin = np.array(rows, dtype=float).reshape(-1, 3)
    if used == "quadratic" and abs(b_glob - b) > 2 * math.hypot(eb_glob, eb):
        # the paper takes k_lin from b of V = a t^2 + b t; an odd response has no t^2 term, so on a
        # stiffening trace that b is biased, and k_lin comes from the windowed odd fits instead
        notes.append(f"the quadratic's own slope b = {b_glob:.4g} ± {eb_glob:.2g} V/s differs from the initial "
                     f"slope {b:.4g} ± {eb:.2g} V/s by {abs(b_glob - b) / math.hypot(eb_glob, eb):.3g} errors; "
                     "k_lin comes from the initial slope")
        base["notes"] = tuple(notes)
    if not b > 0:
        return _fail(trace_id, "non_monotonic", f"the initial slope dV/dt = {b:.3g} ± {eb:.2g} V/s is not "
                     "positive: the trace does not start with a pull", **base)
    if beta * b < vs <= beta * (b + eb):
        return _fail(trace_id, "k_lin_unresolved", f"the initial bead speed beta*dV/dt = {beta * b:.4g} ± "
                     f"{beta * eb:.2g} um/s is within one error of the stage speed {vs:g} um/s: k_lin has no upper "
                     "bound (k_lin >> k_trap; a stiffer trap or a slower stage resolves it)", **base)
    if not beta * b < vs:
        within = beta * (b - 3 * eb) < vs
        return _fail(trace_id, "k_lin_unresolved", f"the initial bead speed beta*dV/dt = {beta * b:.4g} ± "
                     f"{beta * eb:.2g} um/s " + (f"is within its error of the stage speed {vs:g} um/s: k_lin is "
                     "beyond what this trap resolves (k_lin >> k_trap; a stiffer trap or a slower stage resolves "
                     "it)" if within else f"exceeds the stage speed {vs:g} um/s: check beta and the stage speed"),
                     **base)
    if beta * (b + 2 * eb) >= vs:
        notes.append("k_lin has no upper bound at 2 errors: the initial bead speed is within 2 errors of the "
                     "stage speed (k_lin >> k_trap)")
        base["notes"] = tuple(notes)
    klin = k * beta * b / (vs - beta * b)
    # k_lin is convex in b and diverges at beta*b = v: where the linear error understates the upper
    # side, the error is the distance to k_lin(b + error)
    klin_err = max(abs(k * beta * vs / (vs - beta * b) ** 2) * eb,
                   k * beta * (b + eb) / (vs - beta * (b + eb)) - klin)
    return TraceResult(trace_id, True, "ok", f"{used} fit of degree {d}, R^2 = {r2:.5f}; k_lin from "
                       f"the first {w:.3g} s", **base, k_lin_pN_per_um=float(klin),
                       k_lin_err_pN_per_um=float(klin_err), k_lin_window_s=float(w),
                       slope_V_per_s=float(b), slope_err_V_per_s=float(eb),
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
