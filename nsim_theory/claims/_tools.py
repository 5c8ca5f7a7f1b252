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
    """x -> fn'(x) by mpmath's numerical differentiation (no symbolic derivative)."""
    return lambda x: mpmath.diff(fn, x)


def root(fn: Callable, target, lo, hi) -> mpmath.mpf:
    """x in (lo, hi) with fn(x) = target > 0, fn increasing and positive on (lo, hi).

    mpmath.findroot (Anderson) on log fn - log target, bracketed by doubling the upper
    end (or by approaching a finite ``hi``); nothing of :mod:`nsim_theory.exact` is used.
    """
    target = mpmath.mpf(target)
    lt = mpmath.log(target)
    lo = mpmath.mpf(lo)
    a = lo + (mpmath.mpf(1) if math.isinf(hi) else (mpmath.mpf(hi) - lo)) / 2
    while fn(a) > target:                           # lower end of the bracket
        a = lo + (a - lo) / 16
    b = a
    for j in range(1, 4000):
        if math.isinf(hi):
            b = a * mpmath.mpf(2) ** j
        else:
            b = mpmath.mpf(hi) - (mpmath.mpf(hi) - a) * mpmath.mpf(2) ** (-j)
        if fn(b) >= target:
            break
    else:
        raise ValueError(f"no bracket for fn(x) = {target}")
    return mpmath.findroot(lambda x: mpmath.log(fn(x)) - lt, (a, b), solver="anderson")


class Chain(NamedTuple):
    sigma: mpmath.mpf
    gamma: mpmath.mpf
    k_lin: mpmath.mpf
    x_eff: mpmath.mpf
    feff: mpmath.mpf


def chain(lw: Law, sigma, dps: int = DPS) -> Chain:
    """sigma -> gamma -> k_lin -> x_eff -> F_eff by the independent route (SI Eq. 16).

    k_lin - k0 is as small as sigma^2 (odd laws), and numerical differentiation loses
    digits relative to k0, so the working precision grows by 2 log10(1/sigma) digits.
    """
    s = mpmath.mpf(sigma)
    extra = max(0, int(-2 * mpmath.log10(s))) if 0 < s < 1 else 0
    with mpmath.workdps(dps + 10 + extra):
        s = mpmath.mpf(sigma)
        gamma = root(lw.mp.f, s, 0, lw.domain[1])
        k = mpmath.diff(lw.mp.f, gamma)
        x = root(diff(lw.mp.odd), k, 0, lw.odd_domain[1])
        return Chain(s, gamma, k, x, lw.mp.odd(x))


def S(lw: Law, k, odd: bool = False) -> tuple[mpmath.mpf, mpmath.mpf]:
    """(S(k), f'^-1(k)) or (S~(k), f~'^-1(k)) by the independent route (SI Eqs. 27-28)."""
    fn = lw.mp.odd if odd else lw.mp.f
    hi = lw.odd_domain[1] if odd else lw.domain[1]
    x = root(diff(fn), k, 0, hi)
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
