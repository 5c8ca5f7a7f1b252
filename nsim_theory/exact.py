"""Exact F_eff: mpmath at any precision, the reference every other method is judged by.

Each map of the NSIM chain (SI Eq. 16) is evaluated by bracketed root finding at a
working precision raised until the cancellation k_lin - k0 (which loses about
log10(k0 / (k_lin - k0)) digits in the weak regime) is paid for, so the requested
number of significant digits is actually delivered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Iterable

import mpmath
import sympy as sp

from .calculus import classical_diff
from .errors import ConvergenceError, DomainError, NotInvertibleError
from .existence import knl_profile
from .forms import mp_value
from .kinks import refine
from .laws import Law, X, as_law

__all__ = ["EdgeUnresolved", "ExactPoint", "feff_exact", "feff_exact_many", "feff_fixed_precision", "invert_increasing"]

_GUARD = 12  # guard digits beyond the requested precision
_MAX_DPS = 20000  # beyond this the cancellation k_lin - k0 is refused (ConvergenceError)


@dataclass(frozen=True)
class ExactPoint:
    """One point of the NSIM chain sigma -> gamma -> k_lin -> x_eff -> F_eff (mpmath values)."""

    sigma: mpmath.mpf
    gamma: mpmath.mpf      # prestrain, f^-1(sigma)
    k_lin: mpmath.mpf      # f'(gamma)
    x_eff: mpmath.mpf      # (f~')^-1(k_lin)
    feff: mpmath.mpf       # f~(x_eff)
    digits: int            # significant digits requested
    working_dps: int       # decimal precision actually used

    @property
    def ratio(self) -> mpmath.mpf:
        """F_eff / sigma: 1/a in the paper's Eq. 1 (constant where NSIM is exact)."""
        return self.feff / self.sigma


class EdgeUnresolved(ConvergenceError):
    """The root lies closer to the finite end of its interval than the working precision
    resolves (x = end - u with u below one unit in the last place of end): more digits are needed."""


_SQUARINGS = 40  # an infinite bracket grows by squaring up to 2^(2^40): beyond that, no bracket
#: ... and never past x = 2^(2^17) ~ 1e39456: the cost of one mpmath exp(-x) grows with the bits
#: of x, so a bounded g hunted further hangs instead of failing
_MAX_MAG = 2 ** 17


def invert_increasing(g: Callable, dg: Callable, target, lo, hi, *, what: str, pole: bool = False) -> mpmath.mpf:
    """Solve g(x) = target for x in [lo, hi) where g is increasing and g(lo) <= target.

    ``hi`` may be ``mpmath.inf``: the bracket then grows by doubling and squaring (any finite
    root is reached in tens of steps). A finite ``hi`` is approached by halving the distance;
    when that distance falls below the working precision, :class:`EdgeUnresolved` is raised
    (g is never evaluated at ``hi`` itself, where it may have a pole). Where g is bounded at
    a finite ``hi`` and below the target there, the answer is a DomainError; pass ``pole=True``
    where g is known to be unbounded at ``hi`` (an irrational end such as pi/2 rounded to the
    working precision may lie beyond the pole, where g has the wrong sign). Wide brackets are
    narrowed geometrically, then Newton steps on ``dg`` safeguarded by bisection refine the
    root to the current mpmath precision.
    """
    a = mpmath.mpf(lo)
    if mpmath.isinf(hi):
        b = mpmath.mpf(1) if a < 1 else 2 * a
        grow = lambda b: 2 * b if b < 4 else b * b  # noqa: E731
        steps = 4 + _SQUARINGS
    else:
        b = (a + hi) / 2
        grow = lambda b: (b + hi) / 2  # noqa: E731
        steps = 4 * mpmath.mp.prec
    for _ in range(steps):
        if not mpmath.isinf(hi) and b >= hi:
            if not pole:
                _beyond_end(g, target, hi, what)
            raise EdgeUnresolved(f"{what}: the root is within {mpmath.nstr(abs(hi) * mpmath.eps, 3)} of the end "
                                 f"x = {mpmath.nstr(hi, 8)}, closer than {mpmath.mp.dps} digits resolve")
        if mpmath.isinf(hi) and mpmath.mag(b) > _MAX_MAG:
            raise ConvergenceError(f"{what}: no bracket for the target {mpmath.nstr(target, 8)} up to "
                                   f"x = {mpmath.nstr(a, 3)} (the function stays below it: bounded?)")
        try:
            above = g(b) >= target
        except ZeroDivisionError:   # b rounds onto the pole at this precision (x/(1 - x/sqrt(2)) at 1e65)
            raise EdgeUnresolved(f"{what}: x = {mpmath.nstr(b, 8)} rounds onto the end at {mpmath.mp.dps} digits") from None
        if above:
            break
        a, b = b, grow(b)
    else:
        if mpmath.isinf(hi):
            raise ConvergenceError(f"{what}: no bracket for the target {mpmath.nstr(target, 8)} "
                                   f"up to x = {mpmath.nstr(b, 3)}")
        raise EdgeUnresolved(f"{what}: no bracket below the end x = {mpmath.nstr(hi, 8)} at {mpmath.mp.dps} digits")
    if a == 0 and b > 0:
        # a root near 0 (tiny stresses): bracket it in log scale (b -> b^2) and bisect
        # geometrically, so sigma = 1e-300 costs tens of steps, not a Newton crawl from 1
        c = min(b, mpmath.mpf("0.5"))
        for _ in range(24):      # down to 2^(-2^24): far below any root a precision can resolve
            if g(c) < target:
                break
            b, c = c, c * c
        else:
            c = 0                # the target is not above g near 0 at this precision
        if c > 0:
            a = c
    if a > 0:
        while b > 2 * a:         # a wide bracket (near 0, or from squaring): bisect in log scale
            mid = mpmath.sqrt(a * b)
            if g(mid) >= target:
                b = mid
            else:
                a = mid
    eps = mpmath.mpf(2) ** (-mpmath.mp.prec + 4)
    x = b
    for _ in range(20 * mpmath.mp.prec):
        r = g(x) - target
        if r == 0:
            return x
        if r > 0:
            b = x
        else:
            a = x
        if b - a <= eps * abs(b):
            return (a + b) / 2
        slope = dg(x)
        if slope > 0 and abs(r / slope) <= eps * abs(x):
            return x  # the Newton correction is below the working precision
        step = x - r / slope if slope > 0 else None
        # Newton inside the bracket, bisection when it would leave it or stalls
        x = step if step is not None and a < step < b and abs(step - x) < (b - a) / 2 else (a + b) / 2
    raise ConvergenceError(f"{what}: no convergence in {20 * mpmath.mp.prec} steps "
                           f"(bracket [{mpmath.nstr(a, 12)}, {mpmath.nstr(b, 12)}])")


def _beyond_end(g: Callable, target, hi, what: str) -> None:
    """DomainError if g is finite at the end hi and below the target there (g is continuous
    and increasing up to hi, so no precision reaches the target); a pole (or a value at or
    above the target) returns: the root is just unresolved."""
    try:
        v = g(hi)
    except (ZeroDivisionError, ValueError, OverflowError):
        return
    if mpmath.isfinite(v) and v < target:
        raise DomainError(f"{what}: the target {mpmath.nstr(target, 8)} is beyond the range of the map "
                          f"(its value at the end x = {mpmath.nstr(hi, 17)} is {mpmath.nstr(v, 17)})")


def _edge_digits(x, end) -> int:
    """Digits lost near a finite end: x = end - u carries u only to |end| * 10^-dps, so
    every quantity that depends on u (f ~ 1/u^2 at a pole) loses log10(|end| / u) digits."""
    if mpmath.isinf(end) or end == 0 or x is None:
        return 0
    u = end - x
    return int(mpmath.ceil(mpmath.log10(abs(end) / u))) if u > 0 else 0


@lru_cache(maxsize=256)
def _check_invertible(law: Law) -> None:
    """Raise NotInvertibleError if the odd part of f is linear (k_nl constant: F_eff exists nowhere).

    A k_nl that is not monotonic is allowed: F_eff exists wherever the preimage of k_lin
    is unique (:data:`nsim_theory.existence.FEFF_EXISTS`), decided per point in :func:`_chain`.
    """
    if (not law.d2odd.has(X) and sp.simplify(law.d2odd) == 0) or knl_profile(law).constant:
        raise NotInvertibleError(
            f"the odd part of f(x) = {law.f} is linear (f~(x) = {sp.simplify(law.odd)}): k_nl is constant, "
            "so a probe force cannot reproduce any stiffening and F_eff does not exist")


def feff_exact(law: Law | str, sigma, digits: int = 50) -> ExactPoint:
    """F_eff(sigma) and the intermediate maps to ``digits`` significant digits.

    Raises
    ------
    DomainError
        sigma < 0, sigma at or beyond sup f, or k_lin < k0 (a compression-softened
        point where NSIM has no answer), or k_lin beyond the range of k_nl.
    NotInvertibleError
        The odd part of f is linear.
    """
    law = as_law(law)
    if digits < 1:
        raise ValueError(f"digits must be a positive integer, got {digits}")
    _check_invertible(law)
    # f(x) written as exp(mu x) - 1 (or any sum of O(1) terms) cancels to ~log10(k0/sigma)
    # digits near 0, and f~(x_eff) to about half of that: pay for it up front.
    with mpmath.workdps(20):
        s = abs(mpmath.mpmathify(sigma))
        small = 0 if s == 0 else max(0, int(mpmath.ceil(-mpmath.log10(s / abs(mp_value(law.numeric_view.k0_exact))))))
    dps = digits + _GUARD + small
    while True:
        with mpmath.workdps(dps):
            try:
                point, edge = _chain(law, mpmath.mpmathify(sigma), digits, dps)
            except EdgeUnresolved:
                # a root closer to a finite domain end (a pole of f) than this precision
                # resolves: double it (the distance itself is measured once resolved)
                if dps >= _MAX_DPS:
                    raise
                dps = min(_MAX_DPS, 2 * dps)
                continue
            if point.sigma == 0:
                return point
            gap = abs(point.k_lin - mp_value(law.numeric_view.k0_exact))
            # k_lin - k0 can vanish faster than sigma (like sigma^2 when the quadratic
            # coefficient is 0): a gap of 0 or at the rounding level means every digit of
            # it was lost, so the precision is at least doubled and the gap measured again
            lost = dps if gap == 0 else int(mpmath.ceil(mpmath.log10(point.k_lin / gap)))
        need = digits + _GUARD + small + lost + edge
        if dps >= need:
            return point
        if gap == 0 and dps >= 4 * (digits + _GUARD + small) and _stays_linear(law, point.gamma, dps):
            raise DomainError(f"sigma = {mpmath.nstr(point.sigma, 8)}: k_lin = k0 (f' - k0 is exactly 0 at "
                              f"f^-1(sigma) = {mpmath.nstr(point.gamma, 8)}): the spring stays linear under "
                              "this stress, so no probe force reproduces its stiffness and NSIM has no answer")
        if dps >= _MAX_DPS:
            raise ConvergenceError(
                f"{law.name}: sigma = {mpmath.nstr(point.sigma, 8)}: k_lin - k0 cancels to more than "
                f"{_MAX_DPS} digits (k_lin - k0 vanishes faster than any power of sigma?), so "
                f"{digits} digits of F_eff cannot be delivered")
        dps = min(_MAX_DPS, max(need, 2 * dps) if gap == 0 else need)


@lru_cache(maxsize=256)
def _excess_stiffness(law: Law):
    """f' - k0 of the tension branch as one mpmath callable (no subtraction of k0 at run time
    where sympy cancels it: an exactly linear piece gives exactly 0)."""
    expr = classical_diff(law.branch(+1)) - law.numeric_view.k0_exact
    return sp.lambdify(X, expr, modules="mpmath")


def _stays_linear(law: Law, gamma, dps: int) -> bool:
    """Whether f' - k0 vanishes exactly at gamma (not only below the working precision)."""
    with mpmath.workdps(dps):
        try:
            return _excess_stiffness(law)(gamma) == 0
        except (ZeroDivisionError, ValueError, TypeError, OverflowError):
            return False


def _chain(law: Law, sigma, digits: int, dps: int) -> tuple[ExactPoint, int]:
    """The chain at the current precision, and the digits lost to the nearness of gamma and
    x_eff to the finite ends of their intervals (:func:`_edge_digits`)."""
    if not mpmath.isfinite(sigma) or sigma < 0:
        raise DomainError(f"sigma = {mpmath.nstr(sigma, 8)}: NSIM infers tensile stress, sigma must be >= 0")
    zero = mpmath.mpf(0)
    k0 = mp_value(law.numeric_view.k0_exact)
    if sigma == 0:
        return ExactPoint(sigma, zero, k0, zero, zero, digits, dps), 0
    lo, hi = law.domain
    smax = law.sigma_max
    if math.isfinite(smax) and sigma >= smax:
        raise DomainError(f"sigma = {mpmath.nstr(sigma, 8)} is beyond the largest tension of {law.name} "
                          f"(sup f = {smax:g})")
    mp = law.mp
    top = mpmath.inf if math.isinf(hi) else mp_value(law.exact_end("hi"))    # pi/2 for tan, at this precision
    gamma = invert_increasing(mp.f, mp.df, sigma, 0, top, what=f"f^-1({mpmath.nstr(sigma, 8)})",
                              pole=math.isinf(smax))
    edge = _edge_digits(gamma, top)
    k_lin = mp.df(gamma)
    if k_lin < k0:
        raise DomainError(f"sigma = {mpmath.nstr(sigma, 8)}: k_lin = {mpmath.nstr(k_lin, 8)} < k0 = "
                          f"{mpmath.nstr(k0, 8)} (the spring softens under this stress), so no probe "
                          "force gives the same stiffness and NSIM has no answer")
    if k_lin == k0:   # k_lin - k0 below this precision: provisional, feff_exact raises the precision
        return ExactPoint(sigma, gamma, k_lin, zero, zero, digits, dps), edge
    piece = knl_profile(law).piece_for(k_lin - k0, k_lin)    # the one monotone piece of k_nl holding k_lin
    start, end = _piece_ends(law, piece)
    what = f"(f~')^-1({mpmath.nstr(k_lin, 8)})"
    if piece.rising:
        x_eff = invert_increasing(mp.dodd, mp.d2odd, k_lin, start, end, what=what, pole=math.isinf(piece.k_b))
    else:   # a unique preimage on a falling piece: solve -k_nl(x) = -k_lin
        x_eff = invert_increasing(lambda x: -mp.dodd(x), lambda x: -mp.d2odd(x), -k_lin, start, end, what=what)
    edge = max(edge, _edge_digits(x_eff, end))
    return ExactPoint(sigma, gamma, k_lin, x_eff, mp.odd(x_eff), digits, dps), edge


def _piece_ends(law: Law, piece) -> tuple:
    """A piece's ends at the working precision: a kink of f~ located to it (k_nl jumps there, so
    a float end off by one ulp would put a sliver of the next piece inside the bracket), the
    exact end of the odd domain (pi/2 for tan), an extremum of k_nl at its 40 digits."""
    def at(x: float, x_mp, kink: bool):
        if math.isinf(x):
            return mpmath.inf
        if kink:
            return refine(law, x_mp)
        if x == law.odd_domain[1]:
            return mp_value(law.exact_end("odd"))
        return +x_mp if x_mp is not None else mpmath.mpf(x)
    return at(piece.a, piece.a_mp, piece.kink_a), at(piece.b, piece.b_mp, piece.kink_b)


def feff_exact_many(law: Law | str, sigmas: Iterable, digits: int = 50) -> list[ExactPoint]:
    """:func:`feff_exact` over an iterable of stresses (the law is prepared once)."""
    law = as_law(law)
    return [feff_exact(law, s, digits) for s in sigmas]


def feff_fixed_precision(law: Law | str, sigma, dps: int) -> ExactPoint:
    """The NSIM chain at exactly ``dps`` decimal digits, without raising the precision.

    For measuring what a fixed mpmath precision delivers (the stability map); use
    :func:`feff_exact` for a result that is correct to the digits asked for.
    """
    law = as_law(law)
    _check_invertible(law)
    with mpmath.workdps(dps):
        return _chain(law, mpmath.mpmathify(sigma), dps, dps)[0]
