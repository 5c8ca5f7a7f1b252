"""The initial slope dV/dt at t = 0 of a pull, with an error that covers it.

The probe response is odd, F(−x) = −F(x), so V(t) is odd about the start of the pull
and near t = 0 it is b t + c t³ + e t⁵ + ... (SI §1.1, §4). k_lin comes from b.

The slope is fitted on windows [0, w] that grow geometrically from ``first`` of the trace
to all of it, with two odd polynomials in t/w on each: a short one (``select_terms``
terms, b t + c t³ + e t⁵ by default) and a long one (``report_terms``). Their difference
d = b_short − b_long estimates the short fit's bias at that window; its noise is
sqrt(δ_long² − δ_short²) (nested least squares). The window:

* windows are usable up to the first one whose d exceeds ``kappa`` times its noise there and
  at the next ``persist`` − 1 windows (the bias shows there, and a real bias grows with the
  window; an excess at fewer consecutive windows is noise, and nested windows share data, so
  their excesses come in runs of two). A window further out is not looked at: a bias that
  changes sign can hide behind a cancellation at one window;
* among the usable ones, the window of least estimated mean squared error of the short fit,
  δ_short² + max(d² − noise², 0);
* the slope reported is the long fit's at that window, with the long fit's own error. At a
  window where the short fit's bias is just under the noise, the long fit's bias is smaller by
  (w/scale)^(2(report_terms − select_terms)), so the error reported is its noise (the
  robust bias-corrected inference of local polynomial fits at a boundary: choose the window
  for one order, report the next).

Why these numbers (``select_terms`` = 3, ``report_terms`` = 6, ``kappa`` = 2.5, ``persist`` = 3):
on 312 traces of an independent trace model (a bead pulled through an exponential and a
worm-like-chain-like medium with a pole, k_lin/k0 = 1.2-50, QPD noise 0.2 % and 1 %, traps
of 0.8, 3 and 10 k0) the pulls (b − truth)/error have mean 0.24 and standard deviation 0.90
(5.1 % beyond 1.96); reporting the short fit with an error that adds the drift between
windows (Lepski's rule) gave mean 0.68 and standard deviation 1.33 (14.7 % beyond 1.96, the
largest 7.1), because a bias that grows by less than the noise from one window to the next
passes every pairwise test. On 208 traces of the project's own generator (4 laws, 0.2 % and
0.5 % noise), not used for these choices, ``persist`` = 2 left 9 windows under 10 % of the
trace (two runs of noise excess at the smallest windows), ``persist`` = 3 one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import chebyshev as C

__all__ = ["InitialSlope", "odd_fit", "initial_slope"]


def odd_fit(t: np.ndarray, v: np.ndarray, w: float, terms: int, offset: bool,
            intercept: bool = False) -> tuple[float, ...]:
    """dV/dt at 0 of the least-squares odd polynomial T_1, T_3, ... in t/w, and its standard error
    (and, with ``intercept``, the fitted constant).

    ``offset``: with a free constant (a QPD offset or a start time that is itself estimated).
    The error uses the residual variance of the fit.
    """
    tau = t / w
    X = np.stack([C.chebval(tau, np.eye(2 * j + 2)[2 * j + 1]) for j in range(terms)], axis=1)
    g = np.array([(2 * j + 1) * (-1) ** j for j in range(terms)], dtype=float) / w
    if offset:
        X = np.column_stack([np.ones_like(t), X])
        g = np.concatenate([[0.0], g])
    coef, *_ = np.linalg.lstsq(X, v, rcond=None)
    c0 = (float(coef[0]) if offset else 0.0,) if intercept else ()
    r = v - X @ coef
    dof = max(len(v) - X.shape[1], 1)
    try:
        cov = np.linalg.inv(X.T @ X) * float(r @ r) / dof
    except np.linalg.LinAlgError:
        return (float(g @ coef), math.inf) + c0
    return (float(g @ coef), math.sqrt(max(float(g @ cov @ g), 0.0))) + c0


@dataclass(frozen=True)
class InitialSlope:
    """The slope at t = 0 (V/s), its error, the window it comes from, and every window's fits."""

    slope: float
    error: float
    window_s: float
    # rows (window_s, short-fit slope, its error, long-fit slope, its error)
    windows: np.ndarray = field(repr=False)
    stop_s: float = math.nan     # the first window whose short fit showed a bias (NaN: none did)
    intercept_V: float = 0.0     # the long fit's constant at that window (0 without ``offset``)


def initial_slope(t: np.ndarray, v: np.ndarray, duration_s: float, *, offset: bool = False,
                  select_terms: int = 3, report_terms: int = 6, kappa: float = 2.5, n_windows: int = 14,
                  first: float = 0.03, min_points: int = 20, persist: int = 3) -> InitialSlope:
    """The slope of V at t = 0 from windowed odd polynomials (see the module)."""
    rows = []
    for w in np.geomspace(first, 1.0, n_windows) * duration_s:
        m = t <= w
        if m.sum() < max(min_points, report_terms + 3):
            continue
        rows.append((w, *odd_fit(t[m], v[m], w, select_terms, offset), *odd_fit(t[m], v[m], w, report_terms, offset)))
    if not rows:
        w = float(duration_s)
        rows.append((w, *odd_fit(t, v, w, select_terms, offset), *odd_fit(t, v, w, select_terms, offset)))
    tab = np.array(rows, dtype=float)
    w, b_s, e_s, b_l, e_l = tab.T
    d = b_s - b_l
    noise = np.sqrt(np.maximum(e_l ** 2 - e_s ** 2, 1e-300))
    biased = np.abs(d) > kappa * noise
    # a bias grows with the window, so it shows at the next windows too; an excess at fewer
    # consecutive windows than ``persist`` is noise (nested windows share data, so their noise
    # excesses come in runs)
    persists = biased.copy()
    for k in range(1, persist):
        persists &= np.append(biased[k:], np.ones(k, dtype=bool))
    stop = int(np.argmax(persists)) if persists.any() else w.size
    mse = e_s ** 2 + np.maximum(d ** 2 - noise ** 2, 0.0)
    j = int(np.argmin(mse[: max(stop, 1)]))
    m = t <= w[j]
    c0 = odd_fit(t[m], v[m], float(w[j]), report_terms, offset, intercept=True)[2] if offset and m.sum() > report_terms + 1 else 0.0
    return InitialSlope(float(b_l[j]), float(e_l[j]), float(w[j]), tab,
                        float(w[stop]) if stop < w.size else math.nan, float(c0))
