"""Edge kernels without cancellation: an expression in y = end - x rewritten so that what
vanishes at the end (y = 0) is computed from y itself, not as a difference of O(1) numbers.

Near a finite end x_e of the domain f breaks because some subexpression vanishes there:
``2 - x**2`` at x = sqrt(2), ``cos(exp(x) - 1)`` at x = log(1 + pi/2). Written in y, such a
subexpression is a difference of numbers of order 1 that agree to ~log10(1/y) digits
(``2 - (sqrt(2) - y)**2``), so in float64 it keeps only ~16 - log10(1/y) of them, and the
pole of f amplifies that loss into F_eff (for ``x/sqrt(2 - x**2)`` at sigma = 1e8, relative
errors up to 1.3e-4 with the difference as written). Here each such
subexpression is rewritten with the cancellation done by sympy, exactly:

* a sum that vanishes at y = 0: expanded, every term that depends on y replaced by
  ``t(y) - t(0)`` (the constants cancel exactly), which is ``t(0) * expm1(...)`` of the
  logarithmic increments of its factors (``exp(h)``: h(y) - h(0); ``b**p``:
  p*log1p((b - b0)/b0)), recursively: ``2 - (sqrt(2) - y)**2`` -> ``2*sqrt(2)*y - y**2``,
  ``pi/2 + 1 - (1 + pi/2)*exp(-y)`` -> ``-(1 + pi/2)*expm1(-y)``;
* ``tan(u)`` with u(0) a pole: ``-1/tan(u - u(0))``; ``log(u)`` with u(0) = 1: ``log1p(u - 1)``;
  ``atanh(u)`` at u(0) = +-1, ``acosh(u)`` at u(0) = 1 through log/log1p; and every base,
  argument or increment that vanishes at y = 0 by the sum rule above.

The result is one more candidate form of the kernel: the calibration measures it against
mpmath like every other (:mod:`.calibration`), so a rewrite that does not help is not chosen.
"""

from __future__ import annotations

from functools import lru_cache

import mpmath
import sympy as sp
from sympy.codegen.cfunctions import expm1, log1p

from ..forms import bounded
from ..parsing import X
from ..shape_cache import EXPR, cached_step

__all__ = ["stable_near_zero"]


@lru_cache(maxsize=1024)
def stable_near_zero(expr: sp.Expr) -> sp.Expr:
    """expr (in X = y, the distance to the end, y -> 0+) with every subexpression that
    vanishes at y = 0 computed without cancellation (see the module docstring); expr itself
    where the rewrite fails or runs out of its time limit (2 s)."""
    def compute():
        got = bounded(lambda: _stabilize(expr), seconds=2.0, what="edge kernel rewrite")
        return (got.value if got.ok and got.value is not None else expr), got.ok
    return cached_step("edge-stable", (expr,), compute, EXPR)


def _at0(e: sp.Expr) -> sp.Expr:
    return e.subs(X, 0)


def _is_zero(v: sp.Expr) -> bool:
    """Whether the number (or parameter expression) v is exactly zero."""
    if v == 0:
        return True
    if v.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
        return False
    if v.free_symbols:
        return sp.simplify(v) == 0
    with mpmath.workdps(50):
        try:
            near = abs(complex(sp.N(v, 50))) < 1e-40
        except (TypeError, ValueError):
            return False
    return near and sp.simplify(v) == 0


def _near(v: sp.Expr) -> sp.Float | None:
    """v (a number without x) as a 17-digit Float where it is tiny but not zero (|v| < 1e-6: an end
    not recognised exactly, whose float lies within rounding of the break), else None. The
    float64 kernel then gets v correctly rounded instead of the difference that makes it."""
    if v.free_symbols or _is_zero(v):
        return None
    try:
        with mpmath.workdps(60):
            c = complex(sp.N(v, 60))
    except (TypeError, ValueError):
        return None
    return sp.Float(sp.N(v, 30), 17) if c.imag == 0 and 0 < abs(c.real) < 1e-6 else None


def _stabilize(e: sp.Expr) -> sp.Expr:
    if not e.has(X) or e.is_Atom:
        return e
    args = [_stabilize(a) for a in e.args]
    if isinstance(e, sp.Pow):
        base, p = args
        if base.has(X) and not p.has(X):
            b0 = _at0(base)
            if _is_zero(b0):
                base = _small(base)
            elif (c := _near(b0)) is not None:
                base = c + _small(base - b0)
        return sp.Pow(base, p)
    if isinstance(e, sp.tan):
        (u,) = args
        u0 = _at0(u)
        if _is_zero(sp.cos(u0)):
            return -1 / sp.tan(_small(u - u0))
        if not u0.free_symbols:       # near a pole (pi/2 + k pi) it does not land on exactly
            pole = (sp.floor(sp.N(u0 / sp.pi, 30)) + sp.Rational(1, 2)) * sp.pi
            if (c := _near(u0 - pole)) is not None:
                return -1 / sp.tan(c + _small(u - u0))
        return sp.tan(u)
    if isinstance(e, sp.log):
        (u,) = args
        u0 = _at0(u)
        if _is_zero(u0):
            return sp.log(_small(u))
        if (c := _near(u0)) is not None:
            return sp.log(c + _small(u - u0))
        if _is_zero(u0 - 1):
            return log1p(_small(u - 1))
        return sp.log(u)
    if isinstance(e, sp.atanh):
        (u,) = args
        u0 = _at0(u)
        if _is_zero(u0 - 1):
            return (log1p(u) - sp.log(-_small(u - 1))) / 2
        if _is_zero(u0 + 1):
            return (sp.log(_small(u + 1)) - log1p(-u)) / 2
        return sp.atanh(u)
    if isinstance(e, sp.acosh):
        (u,) = args
        if _is_zero(_at0(u) - 1):
            w = _small(u - 1)
            return log1p(w + sp.sqrt(w * (w + 2)))
        return sp.acosh(u)
    return e.func(*args)


def _small(a: sp.Expr) -> sp.Expr:
    """a, which vanishes at y = 0, as a sum of terms each computed from y without cancellation."""
    if a.is_polynomial(X):          # 2 - (sqrt(2) - y)**2 -> 2*sqrt(2)*y - y**2
        return sp.expand(a)
    terms = sp.Add.make_args(sp.expand(a, log=False, power_exp=True, deep=False)
                             if a.is_Add or a.is_Mul else a)
    if len(terms) == 1 and not a.is_Add:
        t = terms[0]
        if _is_zero(_at0(t)) and t.is_Mul:     # a product: its vanishing factors
            return sp.Mul(*[_small(f) if f.has(X) and _is_zero(_at0(f)) else f for f in t.args])
        return t
    return sp.Add(*[_delta(t) for t in terms if t.has(X)])


def _delta(t: sp.Expr) -> sp.Expr:
    """t(y) - t(0) for one term t, without cancellation where its factors allow."""
    t0 = _at0(t)
    if _is_zero(t0):
        return t
    coeff, g = t.as_independent(X, as_Add=False)
    g0 = t0 / coeff
    factors = sp.Mul.make_args(g)
    if len(factors) == 1 and isinstance(g, sp.exp):      # c*exp(h): c*exp(h0)*expm1(h - h0)
        h = g.args[0]
        h0 = _at0(h)
        return coeff * sp.exp(h0) * expm1(_small(h - h0))
    return coeff * g0 * expm1(sp.Add(*[_log_ratio(f) for f in factors]))


def _log_ratio(f: sp.Expr) -> sp.Expr:
    """log(f(y)/f(0)) for one factor, computed from its increment."""
    if not f.has(X):
        return sp.S.Zero
    f0 = _at0(f)
    if isinstance(f, sp.exp):
        h = f.args[0]
        return _small(h - _at0(h))
    if isinstance(f, sp.Pow) and not f.exp.has(X):
        b = f.base
        b0 = _at0(b)
        return f.exp * log1p(_small(b - b0) / b0)
    if X == f:
        return sp.log(f / f0)       # not reached: X(0) = 0 makes the term vanish
    return log1p(_plain_delta(f, f0) / f0)


def _plain_delta(f: sp.Expr, f0: sp.Expr) -> sp.Expr:
    """f(y) - f(0) for a factor that is a function of an increment: sin, cos, and the rest as is."""
    if isinstance(f, (sp.sin, sp.cos)):
        h = f.args[0]
        h0 = _at0(h)
        d = _small(h - h0)
        if isinstance(f, sp.sin):
            return 2 * sp.cos(h0 + d / 2) * sp.sin(d / 2)
        return -2 * sp.sin(h0 + d / 2) * sp.sin(d / 2)
    return f - f0
