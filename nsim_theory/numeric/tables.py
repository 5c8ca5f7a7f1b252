"""Starting points for Newton: ln(target) -> ln(unknown) tables of each inversion of the chain."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["Table", "make_table", "edge_table", "LazyTable"]


@dataclass
class Table:
    """ln(target) -> ln(unknown) on a uniform grid, for Newton's starting points."""

    u0: float
    h: float
    v: np.ndarray
    s: np.ndarray
    lo_slope: float
    hi_slope: float
    outer: "Table | None" = None

    def __call__(self, lt: np.ndarray) -> np.ndarray:
        t = (lt - self.u0) / self.h
        n = self.v.size
        i = np.clip(t, 0, n - 2).astype(np.intp)
        frac = t - i
        out = np.take(self.v, i) + frac * np.take(self.s, i)
        below = t < 0
        if np.any(below):
            out[below] = (self.outer(lt[below]) if self.outer is not None
                          else self.v[0] + (lt[below] - self.u0) * self.lo_slope)
        above = t > n - 1
        if np.any(above):
            out[above] = (self.outer(lt[above]) if self.outer is not None
                          else self.v[-1] + (lt[above] - (self.u0 + (n - 1) * self.h)) * self.hi_slope)
        return out


def make_table(x: np.ndarray, y: np.ndarray, n: int = 8192, clip: float | None = 1e24) -> Table | None:
    """Table of ln x against ln y from samples of a monotonic map x -> y > 0.

    The fine table spans y in [1/clip, clip] (where the curvature of ln x(ln y) is); a
    coarse table over every finite sample serves the tails, linear extrapolation beyond.
    """
    ok = np.isfinite(y) & (y > 0) & np.isfinite(x) & (x > 0)
    x, y = x[ok], y[ok]
    outer = make_table(x, y, 2048, None) if clip is not None else None
    if clip is not None:
        inner = (y > 1 / clip) & (y < clip)
        x, y = x[inner], y[inner]
    if x.size < 4:
        return outer
    order = np.argsort(y)
    lx, ly = np.log(x[order]), np.log(y[order])
    keep = np.concatenate([[True], np.diff(ly) > 0])
    lx, ly = lx[keep], ly[keep]
    if ly.size < 4:
        return outer
    u = np.linspace(ly[0], ly[-1], n)
    v = np.interp(u, ly, lx)
    h = float(u[1] - u[0])
    s = np.append(np.diff(v), 0.0)
    lo_slope = float((lx[1] - lx[0]) / (ly[1] - ly[0]))
    hi_slope = float((lx[-1] - lx[-2]) / (ly[-1] - ly[-2]))
    return Table(float(u[0]), h, v, s, lo_slope, hi_slope, outer)


def edge_table(kernel: Callable[[np.ndarray], np.ndarray], end: float) -> Table | None:
    """The table of an edge kernel: ln y = ln(end - x) against ln kernel(y), y from 1e-40 to end/2."""
    ys = np.logspace(-40, np.log10(end / 2), 20000)
    return make_table(ys, kernel(ys))


class LazyTable:
    """A table built on its first call: the edge tables serve only stresses near a finite
    end, which a law's first F_eff need not ask for."""

    def __init__(self, build: Callable[[], Table | None]) -> None:
        self._build, self._table = build, None

    def __call__(self, lt: np.ndarray) -> np.ndarray:
        if self._build is not None:
            with np.errstate(all="ignore"):
                self._table, self._build = self._build(), None
        return self._table(lt) if self._table is not None else np.full(np.shape(lt), np.nan)
