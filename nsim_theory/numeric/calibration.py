"""Choosing and measuring a kernel: each candidate form against 90-digit mpmath (once per law
shape), the switch to its Taylor polynomial (per law, without mpmath), its error on demand."""

from __future__ import annotations

import math
from typing import Callable

import mpmath
import numpy as np

from ..errors import LawError
from ..forms import bind_mpmath
from ..shape_cache import cached_step, int_in
from .codes import EPS
from .horner import horner
from .kernels import Kernel, KernelForms, bind

__all__ = ["calibrate"]

_KERNEL_SAFETY = 8.0         # measured kernel error (max over the grid) times this enters the estimate


def _score(e: np.ndarray) -> tuple[int, float]:
    fin = e[np.isfinite(e)]
    return (int(e.size - fin.size), float(np.max(fin, initial=0.0)))


def _overflows(fn: Callable, grid: np.ndarray) -> np.ndarray:
    """Grid points where a float64 callable overflows (inf, or NaN after a value above 1e250)."""
    with np.errstate(all="ignore"):
        try:
            v = np.abs(np.asarray(fn(grid.copy()), dtype=float)) * np.ones(grid.shape)
        except Exception:   # a form numpy cannot evaluate decides nothing
            return np.zeros(grid.shape, bool)
    big = np.maximum.accumulate(np.where(np.isfinite(v), v, 0.0)) > 1e250
    return np.isinf(v) | (np.isnan(v) & np.concatenate([[False], big[:-1]]))


def _reference(mp_fn: Callable, grid: np.ndarray, skip: np.ndarray | None = None) -> np.ndarray:
    """mp_fn on the grid at 90 digits (the kernels' own cancellation must not reach it); NaN
    where it cannot be evaluated, and at ``skip`` (where float64 overflows, so would the
    reference's cost: sinh(exp(x**2)) at x = 1e3 asks mpmath for a 10^434294 exponent)."""
    ref = []
    skip = np.zeros(grid.shape, bool) if skip is None else skip
    with mpmath.workdps(90):
        for x, sk in zip(grid, skip):
            if sk:
                ref.append(math.nan)
                continue
            try:
                v = mp_fn(mpmath.mpf(float(x)))
                ref.append(float(v) if isinstance(v, mpmath.mpf) and mpmath.isfinite(v) else math.nan)
            except (ZeroDivisionError, ValueError, OverflowError, TypeError):
                ref.append(math.nan)
    return np.array(ref)


def _rel_error(vals: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """|vals - ref| / |ref| where ref is a usable number (0 elsewhere), inf where vals is not finite."""
    good = np.isfinite(ref) & (ref != 0)
    e = np.full(ref.shape, np.inf)
    with np.errstate(all="ignore"):
        e[good] = np.abs(vals[good] - ref[good]) / np.abs(ref[good])
    e[~good] = 0.0
    return np.where(np.isfinite(e), e, np.inf)


def _long_double(c: mpmath.mpf) -> np.longdouble:
    """c rounded once (to nearest, ties to even) to a long double, from its binary mantissa and
    exponent: no decimal string, no mpmath arithmetic (168 of them a law)."""
    sign, man, exp, bc = c._mpf_
    if not man:
        return np.longdouble(0.0) if bc == 0 else np.longdouble(mpmath.nstr(c, 24))   # inf, nan
    bits = np.finfo(np.longdouble).nmant + 1
    if bc > bits:
        shift = bc - bits
        half, rest = 1 << (shift - 1), man & ((1 << shift) - 1)
        man >>= shift
        if rest > half or (rest == half and man & 1):
            man += 1
        exp += shift
    v = np.ldexp(np.longdouble(man >> 32) * np.longdouble(2 ** 32) + np.longdouble(man & 0xFFFFFFFF), exp)
    return -v if sign else v


def _taylor_switch(direct: Callable, taylor: list, grid: np.ndarray) -> tuple[np.ndarray | None, float]:
    """Where the Taylor polynomial should replace the direct form: measured against the
    polynomial itself (40-digit coefficients, evaluated in long double) where its truncation
    is negligible, with its own truncation and rounding errors modelled from its terms. No
    mpmath: this is the part of a kernel's calibration every law pays.
    """
    tc = np.array([float(c) for c in taylor])
    tl = np.array([_long_double(c if isinstance(c, mpmath.mpf) else mpmath.mpf(c)) for c in taylor])
    nz = [j for j, c in enumerate(taylor) if c != 0]
    if not nz:
        return None, 0.0
    xl = grid.astype(np.longdouble)
    with np.errstate(all="ignore"):
        P = horner(tl, xl.copy())
        absP = horner(np.abs(tl), xl.copy())
        if nz[-1] < len(taylor) - 3:    # exact zeros at the end: a polynomial, nothing truncated
            trunc = np.zeros_like(xl)
        else:                           # the tail is about the size of the last two terms kept
            trunc = sum(np.abs(tl[j]) * xl ** j for j in nz[-2:]) / np.abs(P)
        e_tay = (trunc + 2 * EPS * absP / np.abs(P)).astype(float)
        known = np.isfinite(e_tay) & (trunc < 1e-18) & (P != 0)
        d = direct(grid.copy())
        e_dir = np.where(known, np.abs((d - P) / P).astype(float), 0.0)
        e_dir = np.where(np.isfinite(d) | ~known, e_dir, 1.0)
    e_tay = np.where(np.isfinite(e_tay), e_tay, 1.0)
    # split index i: Taylor on grid[:i], direct on grid[i:]; minimise the worst error, then the sum
    n = grid.size
    head = np.concatenate([[0.0], np.maximum.accumulate(e_tay)])
    tail = np.concatenate([np.maximum.accumulate(e_dir[::-1])[::-1], [0.0]])
    csum = np.concatenate([[0.0], np.cumsum(e_tay)]) + np.concatenate([np.cumsum(e_dir[::-1])[::-1], [0.0]])
    worst = np.maximum(head, tail)
    i = int(np.lexsort((csum, worst))[0])
    if i > 0 and worst[i] < 0.5 * tail[0]:
        return tc, float(grid[i - 1]) if i == n else float(np.sqrt(grid[i - 1] * grid[i]))
    return None, 0.0


def _choice(kf: KernelForms, floats: tuple, grid: np.ndarray, ref: Callable[[], np.ndarray]) -> int:
    """The index of the candidate form with the smallest error against mpmath at this (the
    shape's first) law, -1 if none can be evaluated; kept on disk with the shape's other
    symbolic results (:mod:`nsim_theory.shape_cache`), so a new process compiles only that form."""
    def compute() -> tuple[int, bool]:
        scores = {}
        for i in range(len(kf.forms)):
            fn = kf.candidate(i)
            if fn is None:      # numpy cannot print it: not a candidate
                continue
            try:
                scores[i] = _score(_rel_error(np.asarray(bind(fn, floats)(grid.copy()), dtype=float), ref()))
            except Exception:  # a form numpy cannot evaluate scores last
                scores[i] = (grid.size + 1, math.inf)
        return (min(scores, key=scores.__getitem__) if scores else -1), True
    return cached_step("form-choice", (kf.expr, kf.params, *kf.forms), compute, int_in(-1, len(kf.forms) - 1))


def calibrate(name: str, kf: "KernelForms", floats: tuple, exact: tuple, taylor: list | None,
               grid: np.ndarray) -> Kernel:
    """One kernel of a law: its float64 form, chosen once per law shape (the first law of the
    family measures every candidate against 90-digit mpmath), and its Taylor switch point,
    chosen per law without mpmath (:func:`_taylor_switch`). Its error is measured against
    mpmath when first needed (error estimates)."""
    ref_box: dict[str, np.ndarray] = {}

    def ref() -> np.ndarray:
        if "ref" not in ref_box:
            first = kf.candidate(0)
            ref_box["ref"] = _reference(bind_mpmath(kf.mp, exact), grid,
                                        _overflows(bind(first, floats), grid) if first is not None else None)
        return ref_box["ref"]

    with kf.lock:
        if kf.best is None:
            kf.best = _choice(kf, floats, grid, ref)
    fn = kf.candidate(kf.best) if kf.best >= 0 else None
    if fn is None:
        raise LawError(f"the kernel {name} = {kf.expr} cannot be evaluated in float64")
    source, direct = kf.source(kf.best), bind(fn, floats)
    tc, switch = _taylor_switch(direct, taylor, grid) if taylor is not None else (None, 0.0)

    def measure(kernel: Kernel) -> tuple[float, np.ndarray]:
        e = _rel_error(np.asarray(kernel(grid.copy()), dtype=float), ref())
        # the grid samples the error; between its points a kernel with cancellation can do a few
        # times worse, so the estimate carries a safety factor (inf where it was not finite)
        local = np.maximum(_KERNEL_SAFETY * e, EPS)
        finite = local[np.isfinite(local)]
        return (float(np.max(finite)) if finite.size else math.inf), local
    return Kernel(name, direct, tc, switch, None, source, measure, grid)
