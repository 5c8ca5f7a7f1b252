"""A QPD trace as an instrument writes it, brought to the form SI §1.1 assumes.

SI §1.1 reads V(t) of a pull that starts at t = 0 from rest, with V(0) = 0 and V rising.
An instrument's file often has a constant QPD offset, a stretch at rest before the stage
starts and after it stops, and the sign of the detector axis reversed. Each of these is
found here, removed, and reported as a note on the trace (never a failure):

* **polarity**: the pull moves the bead away from the trap centre, so |V| grows; a trace
  whose end lies below its start is multiplied by −1;
* **rest before the pull**: a change-point fit, V = c before t_s and c + odd polynomial in
  τ = t − t_s (``terms`` terms: b τ + d τ³ + ...) after it, over the start of the pull (up to ``region`` of the range); t_s
  minimises the residual sum of squares. The samples before t_s are a rest when they show no
  slope of their own and are flatter than the pull's initial slope b by more than ``rest_z``
  errors: the bead's speed changes smoothly through a pull, so a flat stretch that meets it at
  a kink is the stage at rest (a smooth polynomial from the first sample can mimic such a
  start nearly as well, so a comparison of residuals alone misses rests at 1 % noise);
* **rest after the pull**: the same at the end, V = c_e after t_e, with a cubic in t_e − t
  before; it also has to lower the residual sum of squares by ``detect`` noise variances;
* **offset**: c, removed where it differs from 0 by more than ``offset_z`` of its errors
  (a trace without a rest gets c from the same fit with t_s at its first sample).

The noise is the robust scale of second differences, sd = 1.4826 MAD(Δ²V) / √6, which a
smooth pull does not change, so every threshold here is in units of the trace's own noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

__all__ = ["ConditionedTrace", "condition_trace", "noise_sd"]


def noise_sd(v: np.ndarray) -> float:
    """White-noise standard deviation of samples ``v`` from their second differences."""
    d2 = np.diff(np.asarray(v, dtype=float), 2)
    if d2.size < 3:
        return float("nan")
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


@dataclass(frozen=True)
class ConditionedTrace:
    """The pull alone: t from its start, V from the rest level, rising; and what was done."""

    time_s: np.ndarray
    voltage_V: np.ndarray
    notes: tuple[str, ...]
    offset_V: float             # the rest level removed (0 when none was found)
    offset_err_V: float
    start_s: float              # where the pull starts, in the file's time
    end_s: float                # where it ends, in the file's time
    inverted: bool
    fit_offset: bool            # the k_lin fits must keep a free offset (the start is estimated)
    noise_V: float
    rest_before: bool = False   # a rest before the pull was found (so the start is estimated)


def _hinge_rss(t: np.ndarray, v: np.ndarray, ts: float, scale: float, end: bool, terms: int = 6):
    """Least squares of V = c + poly((t − ts)_+) (or of (ts − t)_+ at the end, where the slope of V
    before ts is then −coef[1] / scale): (rss, coef, cov)."""
    tau = np.clip((ts - t) if end else (t - ts), 0.0, None) / scale
    # at the start the pull is odd about t_s (SI §4); at the end the trace just stops
    powers = (1, 2, 3) if end else tuple(range(1, 2 * terms, 2))
    X = np.column_stack([np.ones_like(t)] + [tau ** p for p in powers])
    coef, *_ = np.linalg.lstsq(X, v, rcond=None)
    r = v - X @ coef
    rss = float(r @ r)
    try:
        cov = np.linalg.inv(X.T @ X)
    except np.linalg.LinAlgError:
        cov = np.full((X.shape[1],) * 2, np.inf)
    return rss, coef, cov


def _line_slope(t: np.ndarray, v: np.ndarray, sd: float) -> tuple[float, float]:
    """Least-squares slope of samples and its error for noise ``sd``."""
    tc = t - t.mean()
    sxx = float(tc @ tc)
    if t.size < 3 or not sxx > 0:
        return 0.0, math.inf
    return float(tc @ (v - v.mean())) / sxx, sd / math.sqrt(sxx)


def _is_rest(t: np.ndarray, v: np.ndarray, sd: float, pull_slope: float, z: float) -> bool:
    """Whether samples are a rest next to a pull whose slope there is ``pull_slope``: no slope of
    their own beyond 3 errors, and flatter than the pull by more than ``z`` errors (a pull's
    speed changes smoothly, so a flat stretch that meets it at a kink is the stage at rest)."""
    if t.size < 5:
        return False
    b, e = _line_slope(t, v, sd)
    return abs(b) <= 3 * e and pull_slope - b > z * e


def _change_point(t: np.ndarray, v: np.ndarray, lo: float, hi: float, scale: float, end: bool,
                  terms: int = 6):
    """t_s in [lo, hi] minimising the hinge fit's rss: a grid, then a bounded refinement."""
    grid = np.linspace(lo, hi, 60)
    rss = [_hinge_rss(t, v, g, scale, end, terms)[0] for g in grid]
    i = int(np.argmin(rss))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    if b > a:
        res = minimize_scalar(lambda x: _hinge_rss(t, v, x, scale, end, terms)[0], bounds=(a, b), method="bounded",
                              options={"xatol": 1e-9 * max(abs(hi - lo), 1e-300)})
        if res.fun < rss[i]:
            return float(res.x)
    return float(grid[i])


def condition_trace(time_s: np.ndarray, voltage_V: np.ndarray, *, detect: float = 25.0,
                    region: float = 0.25, end_region: float = 0.25, offset_z: float = 4.0,
                    terms: int = 6, rest_z: float = 3.5) -> ConditionedTrace:
    """Find and remove polarity, rest before and after the pull, and the QPD offset.

    ``time_s`` increasing and finite, ``voltage_V`` finite. ``detect``: how many noise
    variances a change point must lower the residual sum of squares by to count as a rest
    segment. ``region``: the change-point fits use the part of the trace where V is within
    this fraction of its range from the rest level (start) or the final level (end).
    """
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(voltage_V, dtype=float)
    n = t.size
    notes: list[str] = []
    sd = noise_sd(v)
    m = max(5, n // 20)
    inverted = bool(np.mean(v[-m:]) < np.mean(v[:m]))
    if inverted:
        v = -v
        notes.append("inverted polarity: V falls during the pull, so it was multiplied by -1")
    k = max(5, n // 200)
    smooth = np.convolve(v, np.ones(k) / k, mode="same")
    smooth[: k // 2], smooth[n - k // 2:] = smooth[k // 2], smooth[n - k // 2 - 1]
    base = float(np.median(v[: max(5, n // 100)]))
    top = float(np.median(v[-max(5, n // 100):]))
    span = top - base
    start_s, end_s, offset, offset_err, fit_offset = float(t[0]), float(t[-1]), 0.0, 0.0, False
    if not (span > 0 and math.isfinite(sd) and sd > 0) or n < 40:
        return ConditionedTrace(t - t[0], v, tuple(notes), 0.0, 0.0, start_s, end_s, inverted, False, sd)
    # rest after the pull: the last stretch where V stays at its final level
    i_f = int(np.flatnonzero(smooth < top - 0.1 * span)[-1]) if np.any(smooth < top - 0.1 * span) else 0
    i_r = int(np.flatnonzero(smooth < top - end_region * span)[-1]) if np.any(smooth < top - end_region * span) else 0
    te_lo = float(t[i_f])
    sel = np.arange(i_r, n)
    if te_lo < t[-1] and sel.size >= 20:
        scale = float(t[-1] - t[i_r]) or 1.0
        te = _change_point(t[sel], v[sel], te_lo, float(t[-1]), scale, True)
        gain = _hinge_rss(t[sel], v[sel], float(t[-1]), scale, True)[0] - _hinge_rss(t[sel], v[sel], te, scale, True)[0]
        _, coef_e, _ = _hinge_rss(t[sel], v[sel], te, scale, True)
        if gain > detect * sd ** 2 and _is_rest(t[t > te], v[t > te], sd, -float(coef_e[1]) / scale, rest_z):
            end_s = te
            notes.append(f"rest after the pull removed: the last {t[-1] - te:.3g} s (the pull ends at "
                         f"t = {te:.4g} s)")
    keep = t <= end_s
    t, v, smooth = t[keep], v[keep], smooth[keep]
    # rest before the pull: V at its rest level until the stage starts
    above = np.flatnonzero(smooth > base + 0.5 * region * span)
    i_s = int(above[0]) if above.size else 0
    reg = np.flatnonzero(smooth > base + region * span)
    i_e = max(int(reg[0]) if reg.size else t.size - 1, i_s + 20)
    sel = np.arange(0, min(i_e + 1, t.size))
    scale = float(t[sel[-1]] - t[0]) or 1.0
    ts = _change_point(t[sel], v[sel], float(t[0]), float(t[i_s]), scale, False, terms) if i_s > 0 else float(t[0])
    rss0, coef0, cov0 = _hinge_rss(t[sel], v[sel], float(t[0]), scale, False, terms)
    rss1, coef1, cov1 = _hinge_rss(t[sel], v[sel], ts, scale, False, terms)
    if _is_rest(t[t < ts], v[t < ts], sd, float(coef1[1]) / scale, rest_z):
        start_s = ts
        notes.append(f"rest before the pull removed: the first {ts - float(time_s[0]):.3g} s (the pull "
                     f"starts at t = {ts:.4g} s)")
        offset, offset_err, fit_offset = float(coef1[0]), sd * math.sqrt(max(float(cov1[0, 0]), 0.0)), True
    else:
        offset, offset_err = float(coef0[0]), sd * math.sqrt(max(float(cov0[0, 0]), 0.0))
        if abs(offset) > offset_z * offset_err:
            fit_offset = True
        else:
            offset = 0.0
    if offset != 0.0 and abs(offset) > offset_z * offset_err:
        notes.append(f"QPD offset of {offset:.4g} V removed ({100 * abs(offset) / span:.2g} % of the range; "
                     "V(0) = 0 at rest)")
    keep = t >= start_s
    t, v = t[keep] - start_s, v[keep] - offset
    return ConditionedTrace(t, v, tuple(notes), offset, offset_err, start_s, end_s, inverted, fit_offset, sd,
                            start_s > float(time_s[0]))
