"""The remote reference k_nl(F): several curves far from any cell, combined (SI §1.2)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..errors import DataError
from ._traces import TraceResult, lepski

__all__ = ["ReferenceCurve", "combine_remote", "isotonic_increasing", "pooled_k0"]


def isotonic_increasing(y: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """Weighted least-squares non-decreasing fit to ``y`` (pool adjacent violators)."""
    y = np.asarray(y, dtype=float)
    w = np.ones_like(y) if w is None else np.asarray(w, dtype=float)
    vals: list[float] = []
    wts: list[float] = []
    cnt: list[int] = []
    for yi, wi in zip(y, w):
        vals.append(yi); wts.append(wi); cnt.append(1)
        while len(vals) > 1 and vals[-2] > vals[-1]:
            v2, w2, c2 = vals.pop(), wts.pop(), cnt.pop()
            v1, w1, c1 = vals.pop(), wts.pop(), cnt.pop()
            wt = w1 + w2
            vals.append((v1 * w1 + v2 * w2) / wt); wts.append(wt); cnt.append(c1 + c2)
    return np.repeat(vals, cnt)


@dataclass(frozen=True)
class ReferenceCurve:
    """k_nl(F) far from the cell, with its location-to-location spread.

    ``k_nl_pN_per_um`` is the geometric mean over curves on ``force_pN`` made
    non-decreasing (isotonic) so it can be inverted; ``log_spread`` is the standard
    deviation of ln k_nl across curves and ``log_sem`` that of the mean.
    ``k0_pN_per_um`` is the mean remote k_lin; ``k0_spread_pN_per_um`` its standard
    deviation over locations; ``k0_heterogeneity_pN_per_um`` the part of that spread
    not explained by the k_lin errors (what an unstressed new location scatters by).
    """

    success: bool
    status: str
    message: str
    force_pN: np.ndarray = field(repr=False)
    k_nl_pN_per_um: np.ndarray = field(repr=False)
    log_spread: np.ndarray = field(repr=False)
    log_sem: np.ndarray = field(repr=False)
    n_curves: np.ndarray = field(repr=False)
    k0_pN_per_um: float
    k0_err_pN_per_um: float
    k0_spread_pN_per_um: float
    k0_heterogeneity_pN_per_um: float = 0.0
    trace_ids: tuple[str, ...] = ()
    # the remote k_lin at every window: rows (window / trace duration, mean, its error, heterogeneity)
    k0_windows: np.ndarray = field(default_factory=lambda: np.empty((0, 4)), repr=False)

    k0_window_fraction: float = math.nan   # the window (of a trace's duration) k0 comes from

    @property
    def force_max_pN(self) -> float:
        return float(self.force_pN[-1])

    @property
    def k_max_pN_per_um(self) -> float:
        return float(self.k_nl_pN_per_um[-1])

    def k_nl(self, force_pN: np.ndarray) -> np.ndarray:
        """Reference k_nl at the forces (NaN outside [0, force_max])."""
        return np.interp(force_pN, self.force_pN, self.k_nl_pN_per_um, left=np.nan, right=np.nan)

    def log_sem_at(self, force_pN: np.ndarray) -> np.ndarray:
        return np.interp(force_pN, self.force_pN, self.log_sem)

    def invert(self, k_pN_per_um: np.ndarray) -> np.ndarray:
        """The force F with k_nl(F) = k: 0 at or below k_nl(0), NaN above the stiffest point."""
        k = np.asarray(k_pN_per_um, dtype=float)
        kk = self.k_nl_pN_per_um
        # strictly increasing abscissa for the inverse (plateaus of the isotonic fit)
        ramp = kk + np.linspace(0, 1e-12, kk.size) * max(kk[-1], 1.0)
        out = np.interp(k, ramp, self.force_pN, left=0.0, right=np.nan)
        return np.where(k > ramp[-1], np.nan, out)


def combine_remote(curves: Sequence[TraceResult], *, grid_points: int = 300,
                   min_fraction: float = 0.7) -> ReferenceCurve:
    """Combine the usable remote curves into one k_nl(F) on a common force grid.

    The grid runs from 0 to the largest force reached by at least ``min_fraction``
    of the curves; at each force the mean and spread use the curves that reach it.

    Raises DataError when fewer than two curves are usable.
    """
    ok = [c for c in curves if c.success]
    if len(ok) < 2:
        raise DataError(f"the remote reference needs at least 2 usable curves, got {len(ok)} "
                        f"(statuses: {', '.join(f'{c.trace_id}={c.status}' for c in curves) or 'none'})")
    fmax = np.sort([c.force_max_pN for c in ok])[::-1]
    need = max(2, math.ceil(min_fraction * len(ok)))
    ftop = float(fmax[need - 1])
    grid = np.unique(np.concatenate([np.linspace(0.0, ftop, grid_points // 2),
                                     np.geomspace(ftop * 1e-3, ftop, grid_points // 2)]))
    logk = np.stack([np.log(c.k_nl_at(grid)) for c in ok])        # NaN beyond each curve
    n = np.sum(np.isfinite(logk), axis=0)
    keep = n >= 2
    grid, logk, n = grid[keep], logk[:, keep], n[keep]
    with np.errstate(all="ignore"):
        mean = np.nanmean(logk, axis=0)
        spread = np.nanstd(logk, axis=0, ddof=1)
    sem = spread / np.sqrt(n)
    mono = isotonic_increasing(mean, w=n.astype(float))
    k0, k0_err, k0_spread, hetero, table = pooled_k0(ok)
    k0_frac = float(table[np.argmin(np.abs(table[:, 1] - k0)), 0]) if table.shape[0] else math.nan
    msg = (f"{len(ok)} of {len(curves)} remote curves combined up to F = {ftop:.4g} pN; "
           f"k0 = {k0:.4g} ± {k0_err:.2g} pN/um")
    return ReferenceCurve(True, "ok", msg, grid, np.exp(mono), spread, sem, n, k0,
                          k0_err, k0_spread, hetero, tuple(c.trace_id for c in ok), table, k0_frac)


def pooled_k0(curves: Sequence[TraceResult], *, kappa: float = 2.0,
              bias_order: int = 3) -> tuple[float, float, float, float, np.ndarray]:
    """k0 = the remote k_lin, pooled over curves before the window is chosen.

    k_lin of one trace comes from Lepski's rule on growing windows, which stops where
    the window's bias shows at *that trace's* precision. k0 is a mean over n curves, n
    times more precise, so a window chosen per trace leaves a bias that dominates the
    mean's error (on synthetic unstressed traces: +6 % / +12 % for ``powerlaw_buckling``
    at 0.2 % / 0.5 % QPD noise, the mean over 10 curves reporting ±3 %). Here, at every
    window w (a fraction of each trace), the curves' k_lin(w) are averaged, with error
    sqrt(max(s², mean δ²) / n) (s: their spread, which includes the heterogeneity of the
    locations; δ: each fit's own error), and Lepski's rule runs on that sequence. The
    drift to the previous window is scaled to a bias ~ w^``bias_order`` with order 3, not
    the 6 of an analytic odd response: ``powerlaw_buckling`` is piecewise at zero tension,
    its odd part has a |u|u³ term and the slope's bias grows as w³ (seen in the pooled
    sequence). On 48 synthetic sets of 10 remote curves (4 laws, 0.2 % / 0.5 % noise, 6
    seeds): |k0 − truth| > 1.96 errors in 12.5 % with order 6, 6.3 % with order 3.

    Returns (k0, its error, the spread of k_lin over curves at the chosen window, the
    heterogeneity: the part of that spread the fit errors do not explain, and the table of
    rows (window, mean, error, heterogeneity) for every window). Falls back
    to the plain mean of the curves' k_lin when they share fewer than two windows.
    """
    wins: dict[float, list[tuple[float, float]]] = {}
    for c in curves:
        for frac, k, e in np.asarray(c.k_lin_windows, dtype=float).reshape(-1, 3):
            if math.isfinite(k) and math.isfinite(e) and e > 0:
                wins.setdefault(round(float(frac), 9), []).append((k, e))
    n_all = len(curves)
    keys = sorted(f for f, v in wins.items() if len(v) >= max(2, math.ceil(0.7 * n_all)))
    ests, info = [], []
    for f in keys:
        kv = np.array(wins[f])
        m = kv.shape[0]
        sd = float(np.std(kv[:, 0], ddof=1))
        me2 = float(np.mean(kv[:, 1] ** 2))
        ests.append((float(np.mean(kv[:, 0])), math.sqrt(max(sd ** 2, me2) / m), f))
        info.append((sd, me2))
    if len(ests) < 2:
        klin = np.array([c.k_lin_pN_per_um for c in curves])
        kerr = np.array([c.k_lin_err_pN_per_um for c in curves])
        spread = float(np.std(klin, ddof=1))
        return (float(np.mean(klin)), spread / math.sqrt(len(klin)), spread,
                math.sqrt(max(spread ** 2 - float(np.mean(kerr ** 2)), 0.0)), np.empty((0, 4)))
    k0, k0_err, f = lepski(ests, kappa=kappa, bias_order=bias_order)
    sd, me2 = info[keys.index(f)]
    table = np.array([(f_, e[0], e[1], math.sqrt(max(i[0] ** 2 - i[1], 0.0)))
                      for f_, e, i in zip(keys, ests, info)])
    return k0, k0_err, sd, math.sqrt(max(sd ** 2 - me2, 0.0)), table


def reference_from_arrays(force_pN: np.ndarray, k_nl_pN_per_um: np.ndarray, *,
                          log_sem: float | np.ndarray = 0.0, k0_err_pN_per_um: float = 0.0,
                          k0_spread_pN_per_um: float = 0.0) -> ReferenceCurve:
    """A reference curve from a tabulated k_nl(F) (e.g. a published or simulated one)."""
    f = np.asarray(force_pN, dtype=float)
    k = np.asarray(k_nl_pN_per_um, dtype=float)
    if f.ndim != 1 or f.shape != k.shape or f.size < 3 or np.any(np.diff(f) <= 0) or f[0] < 0:
        raise DataError("force_pN must be increasing, >= 0, with >= 3 points matching k_nl_pN_per_um",
                        column="force_pN")
    if not np.all(np.isfinite(k)) or np.any(k <= 0):
        raise DataError("k_nl_pN_per_um must be finite and positive", column="k_nl_pN_per_um")
    sem = np.broadcast_to(np.asarray(log_sem, dtype=float), f.shape).copy()
    mono = np.exp(isotonic_increasing(np.log(k)))
    return ReferenceCurve(True, "ok", "tabulated reference", f, mono, sem * 0, sem,
                          np.ones(f.size, dtype=int), float(mono[0]), k0_err_pN_per_um,
                          k0_spread_pN_per_um, k0_spread_pN_per_um, ())
