"""Vectorised inversion of an increasing map: Newton from table starts, safeguarded by a bracket."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

__all__ = ["newton_solve"]


def newton_solve(fun: Callable, dfun: Callable, target: np.ndarray, x0: np.ndarray,
            lo_end: float, hi_end: float, fast_steps: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve fun(x) = target for x in (lo_end, hi_end), fun increasing; arrays at once.

    A few plain Newton steps from ``x0`` first, accepted where the step sizes show
    quadratic convergence below float64 resolution; the rest by Newton safeguarded with
    a bracket (grown geometrically, then bisection whenever Newton would leave it).
    Returns (x, converged, estimated relative error).
    """
    x = x0.copy()
    dt = x.dtype
    eps = float(np.finfo(dt).eps)
    steps = []
    with np.errstate(all="ignore"):
        for _ in range(fast_steps):
            step = (fun(x) - target) / dfun(x)
            x = x - step
            steps.append(step)
        s1, s2 = np.abs(steps[-2]), np.abs(steps[-1])
        # quadratic convergence: the next correction is about s2^2/s1^2 * s2 (ratio form: no underflow)
        q = s2 / s1
        est = q * q * s2 / np.abs(x)
        done = (q < 0.5) & (est <= eps) & (x > lo_end) & (x < hi_end) & np.isfinite(x) & (s1 > 0)
        est = np.where(done, eps, np.inf)
    if done.all():
        return x, done, est
    idx = np.flatnonzero(~done)
    xs, cs, es = _safeguarded(fun, dfun, target[idx], np.where(np.isfinite(x0[idx]), x0[idx], 0.0),
                              lo_end, hi_end, eps)
    x[idx], done[idx], est[idx] = xs, cs, es
    return x, done, est


def _safeguarded(fun, dfun, target, x0, lo_end, hi_end, eps, max_iter: int = 400):
    n = target.size
    dt = target.dtype
    lo = np.full(n, lo_end, dtype=dt)
    hi = np.full(n, hi_end, dtype=dt)
    converged = np.zeros(n, bool)
    est = np.full(n, np.inf)
    floor = np.finfo(dt).smallest_subnormal
    last = np.full(n, np.inf, dtype=dt)     # the size of the last step taken
    with np.errstate(all="ignore"):
        # grow a bracket above x0 on an infinite side: double until fun >= target
        if math.isinf(hi_end):
            b = np.where((x0 > lo_end) & np.isfinite(x0), x0, 1.0) * 2 + 1e-300
            for _ in range(2200):
                gb = fun(b) - target
                need = ~(gb >= 0)
                if not need.any():
                    break
                lo = np.where(need & (gb < 0), np.maximum(lo, b), lo)
                b = np.where(need, b * 2, b)
                b = np.where(np.isfinite(b), b, np.finfo(dt).max)
            hi = b
        x = np.where((x0 > lo) & (x0 < hi), x0, lo + (hi - lo) / 2)
        act = np.arange(n)
        for _ in range(max_iter):
            xa = x[act]
            r = fun(xa) - target[act]
            slope = dfun(xa)
            lo_a = np.where(r < 0, xa, lo[act])
            hi_a = np.where(r > 0, xa, hi[act])
            lo[act], hi[act] = lo_a, hi_a
            usable = np.isfinite(slope) & (slope > 0) & np.isfinite(r)
            step = np.where(usable, r / np.where(usable, slope, 1), np.inf)
            xn = xa - step
            # bisect where Newton leaves the bracket, or crawls (a step not half the last one:
            # Newton from below on -log(y) gains ~3 decades a step, 1e-608 is 200 steps away)
            bad = ~((xn > lo_a) & (xn < hi_a)) | ~np.isfinite(xn) | (np.abs(step) > 0.5 * last[act])
            # bisect in log scale across decades, from a bracket end at 0 too (the distance to a
            # pole is 1e-260 for atanh(x/2) at sigma = 300: halving from 1 takes ~860 steps)
            low = np.maximum(lo_a, floor) if lo_end == 0 else lo_a
            wide = (low > 0) & (hi_a > 4 * low) & np.isfinite(hi_a)
            mid = np.where(wide, np.sqrt(low) * np.sqrt(hi_a), lo_a + (hi_a - lo_a) / 2)   # no underflow
            xn = np.where(bad, mid, xn)
            tiny = ((~bad & (np.abs(xn - xa) <= 2 * eps * np.abs(xn)))
                    | (hi_a - lo_a <= 4 * eps * np.abs(hi_a)) | (r == 0))
            x[act] = xn
            last[act] = np.abs(xn - xa)
            fin = tiny
            est[act[fin]] = np.maximum(2 * eps, np.abs(step[fin] / xn[fin]) ** 2)
            converged[act[fin]] = True
            act = act[~fin]
            if act.size == 0:
                break
    return x, converged, est
