"""Shared tools of the claim checks, and the *independent* numeric route.

The library evaluates the chain with :mod:`nsim_theory.exact` (its own bracketing
Newton on lambdified symbolic derivatives). The checks here take another road:
``mpmath.findroot`` (Anderson's bracketing method, on log f) for every inverse and
``mpmath.diff`` (numerical differentiation) for every derivative, using nothing of the
law but f itself. A check that agrees with the library through this route is not a
round trip.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Callable, NamedTuple

import mpmath
import sympy as sp

from ..laws import Law
from ..symbolic import strong_regime

DPS = 30
f_ = sp.Function("f")
g_, x_, t_, k_ = sp.symbols("gamma x t k", real=True)
F_PRINTED = (f_(g_ + x_) - f_(g_ - x_)) / 2          # Eq. 4
ODD_GENERIC = (f_(x_) - f_(-x_)) / 2                   # Eq. 5

# laws with a strongly nonlinear regime, one of each kind of asymptotics
STRONG = ("exponential", "wlc", "powerlaw_buckling", "polynomial", "quintic")
CHAIN_LAWS = ("exponential", "wlc", "powerlaw_buckling")
CHAIN_SIGMAS = ("1e-3", "1", "1e3")


def zero(expr: sp.Expr) -> bool:
    return sp.simplify(sp.expand(expr.doit())) == 0


@lru_cache(maxsize=None)
def law(name: str) -> Law:
    return Law(name)


@lru_cache(maxsize=None)
def strong(name: str):
    return strong_regime(law(name))


def mp(value) -> mpmath.mpf:
    if isinstance(value, sp.Basic):
        return mpmath.mpmathify(str(sp.N(value, DPS + 10)))
    return mpmath.mpmathify(value)


def fmt(x, n: int = 6) -> str:
    return mpmath.nstr(x, n) if isinstance(x, mpmath.mpf) else str(x)


def rel(a, b):
    return abs(a - b) / abs(b) if b != 0 else abs(a)


# ---------------------------------------------------------------------------- the independent route
def diff(fn: Callable) -> Callable:
    """x -> fn'(x) by mpmath's numerical differentiation (no symbolic derivative); the step is
    relative to x, so it never crosses a kink at 0 and keeps its digits at x = 1e50."""
    def d(x):
        x = mpmath.mpf(x)
        if x == 0:
            return mpmath.diff(fn, x)
        return mpmath.diff(fn, x, h=abs(x) * mpmath.mpf(2) ** (-(mpmath.mp.prec // 2)))
    return d


def root(fn: Callable, target, lo, hi) -> mpmath.mpf:
    """x in (lo, hi) with fn(x) = target > 0, fn increasing and positive on (lo, hi); lo is 0.

    mpmath.findroot (Anderson) on log fn - log target in a log variable u: x = e^u on an
    infinite domain, x = hi/(1 + e^-u) on (0, hi), so both x -> 0 and x -> hi (or 1e50)
    are a few units of u away; bracketed by stepping u. Nothing of nsim_theory.exact is used.
    """
    target = mpmath.mpf(target)
    lt = mpmath.log(target)
    if lo != 0:
        raise ValueError("root() solves on (0, hi)")
    if mpmath.isinf(hi):
        x_of = mpmath.exp
    else:
        top = mpmath.mpf(hi)
        x_of = lambda u: top / (1 + mpmath.exp(-u))        # noqa: E731
    def g(u):
        v = fn(x_of(u))
        # x_of(u) rounded onto a pole at the end (tan at pi/2): past every target
        return mpmath.log(v) - lt if isinstance(v, mpmath.mpf) and v > 0 else mpmath.inf
    a = b = mpmath.mpf(0)
    step = mpmath.mpf(1)
    while g(a) > 0:
        a -= step
        step *= 2
    step = mpmath.mpf(1)
    while g(b) < 0:
        b += step
        step *= 2
    if a == b:
        return x_of(a)
    while b - a > mpmath.mpf(1) / 4:                     # bisect to a unit-size bracket first
        m = (a + b) / 2
        a, b = (m, b) if g(m) < 0 else (a, m)
    return x_of(mpmath.findroot(g, (a, b), solver="anderson"))


class Chain(NamedTuple):
    sigma: mpmath.mpf
    gamma: mpmath.mpf
    k_lin: mpmath.mpf
    x_eff: mpmath.mpf
    feff: mpmath.mpf


def chain(lw: Law, sigma, dps: int = DPS) -> Chain:
    """sigma -> gamma -> k_lin -> x_eff -> F_eff by the independent route (SI Eq. 16).

    k_lin - k0 is as small as sigma^2 (odd laws), and numerical differentiation loses
    digits relative to k0, so the working precision grows by 2 log10(1/sigma) digits (and by
    log10(sigma) near a finite end of the domain, which x approaches like a power of 1/sigma).
    """
    s = mpmath.mpf(sigma)
    extra = max(0, int(-2 * mpmath.log10(s))) if 0 < s < 1 else 0
    if s > 1 and not math.isinf(lw.domain[1]):
        extra += int(mpmath.log10(s))        # the distance to a finite end shrinks like a power of 1/sigma
    with mpmath.workdps(dps + 10 + extra):
        s = mpmath.mpf(sigma)
        gamma = root(lw.mp.f, s, 0, lw.mp_end("hi"))     # the exact end (pi/2 for tan), at this precision
        k = diff(lw.mp.f)(gamma)
        x = root(diff(lw.mp.odd), k, 0, lw.mp_end("odd"))
        return Chain(s, gamma, k, x, lw.mp.odd(x))


def S(lw: Law, k, odd: bool = False) -> tuple[mpmath.mpf, mpmath.mpf]:
    """(S(k), f'^-1(k)) or (S~(k), f~'^-1(k)) by the independent route (SI Eqs. 27-28)."""
    fn = lw.mp.odd if odd else lw.mp.f
    x = root(diff(fn), k, 0, lw.mp_end("odd" if odd else "hi"))
    return fn(x), x


def large_ks(lw: Law, decades=(8, 10, 12)):
    return [mpmath.mpf(lw.k0) * mpmath.mpf(10) ** d for d in decades]


def chain_points(names=CHAIN_LAWS, sigmas=CHAIN_SIGMAS):
    """(name, sigma, library point from exact, independent point) over laws x stresses."""
    from ..exact import feff_exact
    return [(n, s, feff_exact(law(n), s, DPS), chain(law(n), s)) for n in names for s in sigmas]


def energy(lw: Law) -> Callable:
    """x -> integral_0^x f by mpmath quadrature (not the law's symbolic energy)."""
    return lambda x: mpmath.quad(lw.mp.f, [0, x])
