"""Where a law switches pieces away from x = 0: the kinks of Piecewise, Min, Max, Abs, sign
and Heaviside, at which f' or f'' (so k_nl = f~') may jump.

Each such node contributes a *switch function* u(x) whose sign change is the only place the
node can change what it selects (``Min(a, b)``: a - b; ``Abs(u)``, ``sign(u)``, ``Heaviside(u)``:
u; a Piecewise condition ``a < b``: a - b). Their sign changes inside the domain are found by a
float64 sign scan (mpmath where float64 gives no number) and bisected in mpmath to 40 digits:
a few vectorised scans and ~130 mpmath evaluations per kink, no symbolic solving. A zero of
even order (``Abs((x - 1)**2)``) is no switch and is not reported; a sign change at which f
happens to stay smooth is reported (its jump is 0, and :mod:`nsim_theory.existence` merges it).
Kinks closer to 0 than 1e-15 or beyond 1e300 are not seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import mpmath
import numpy as np
import sympy as sp

from .domain import bisect_sign_change, compiled_callable, finite_value, linear_root
from .parsing import X

__all__ = ["Kink", "switch_functions", "kinks", "odd_kinks", "first_kinks", "refine"]

_DPS = 40                      # digits of a kink's position
#: the scan in t = |x|: 10 points a decade below 1e-6, 40 up to 1e3, 2 up to 1e300
_T = np.unique(np.concatenate([np.logspace(-15, -6, 91), np.logspace(-6, 3, 361), np.logspace(3, 300, 595)]))


@dataclass(frozen=True)
class Kink:
    """A sign change of the switch function ``u`` of f at x (40 digits, x != 0)."""

    x: mpmath.mpf
    u: sp.Expr
    what: str


def switch_functions(expr: sp.Expr) -> tuple[tuple[str, sp.Expr], ...]:
    """(what, u) pairs: a node of expr can only switch where some u(x) changes sign."""
    out: list[tuple[str, sp.Expr]] = []
    for node in sp.preorder_traversal(expr):
        if not isinstance(node, sp.Basic) or not node.has(X):
            continue
        if isinstance(node, (sp.Min, sp.Max)):
            args = [a for a in node.args]
            out.extend((f"{node} switches", a - b) for i, a in enumerate(args) for b in args[i + 1:])
        elif isinstance(node, (sp.Abs, sp.sign, sp.Heaviside)):
            out.append((f"{node} switches", node.args[0]))
        elif isinstance(node, sp.Piecewise):
            for _, cond in node.args:
                for rel in cond.atoms(sp.core.relational.Relational):
                    out.append((f"the Piecewise condition {rel} switches", rel.lhs - rel.rhs))
    seen, unique = set(), []
    for what, u in out:
        if u.has(X) and u not in seen and -u not in seen and u not in (X, -X):   # x itself switches at 0 only
            seen.add(u)
            unique.append((what, u))
    return tuple(unique)


@lru_cache(maxsize=512)
def kinks(f: sp.Expr, lo: float, hi: float) -> tuple[Kink, ...]:
    """The kinks of f (numbers in, x the only symbol) in (lo, hi) \\ {0}, sorted by x."""
    found: list[Kink] = []
    for what, u in switch_functions(f):
        u_mp = _callable(u)
        lin = linear_root(u)
        if lin is not None and lin.is_number:
            with mpmath.workdps(_DPS):
                r = mpmath.mpf(str(sp.N(lin, _DPS + 5))) if lin.is_finite and lin.is_real else None
            if r is not None and r != 0 and lo < r < hi:
                found.append(Kink(r, u, what))
            continue
        u_np = compiled_callable(u, (), "numpy")
        for side in (+1, -1):
            t = _T[_T < (hi if side > 0 else -lo)]
            found.extend(Kink(r, u, what) for r in _sign_changes(u_np, u_mp, side * t))
    found.sort(key=lambda k: k.x)
    out: list[Kink] = []
    with mpmath.workdps(_DPS):
        for k in found:      # the same point from two switch functions (Min and the Abs inside it)
            if out and abs(k.x - out[-1].x) <= mpmath.mpf(10) ** -30 * abs(k.x):
                continue
            out.append(k)
    return tuple(out)


def _callable(u: sp.Expr) -> Callable:
    fn = compiled_callable(u, (), "mpmath")
    return lambda x: fn(x)


def _sign_changes(u_np: Callable, u_mp: Callable, xs: np.ndarray) -> list[mpmath.mpf]:
    """The sign changes of u along xs (ordered away from 0), each bisected to 40 digits."""
    if xs.size == 0:
        return []
    with np.errstate(all="ignore"):
        try:
            v = np.asarray(u_np(xs.copy()), dtype=complex) * np.ones(xs.shape)
            v = np.where(np.abs(v.imag) <= 1e-12 * (1 + np.abs(v.real)), v.real, np.nan)
        except Exception:
            v = np.full(xs.shape, np.nan)
    s = np.sign(v)
    with mpmath.workdps(30):          # where float64 has no number (0 * inf, overflow to NaN): mpmath
        for i in np.flatnonzero(np.isnan(s) | (s == 0)):
            got = finite_value(u_mp, mpmath.mpf(float(xs[i])))
            s[i] = np.nan if got is None else float(mpmath.sign(got))
    out = []
    prev = None                      # (x, sign) of the last point with a nonzero sign
    with mpmath.workdps(_DPS):
        for x, si in zip(xs, s):
            if not (si == 1 or si == -1):
                if math.isnan(si):
                    prev = None      # not a number here: no bracket across it
                continue
            if prev is not None and prev[1] != si:
                r = _bisect(u_mp, mpmath.mpf(prev[0]), mpmath.mpf(float(x)))
                if r is not None:
                    out.append(r)
            prev = (float(x), si)
    return out


@lru_cache(maxsize=512)
def odd_kinks(law) -> tuple[Kink, ...]:
    """The kinks of the odd part f~(x) = (f(x) - f(-x))/2 on (0, m): |x| of every kink of f
    inside the odd domain, sorted."""
    lo, hi = law.domain
    m = law.odd_domain[1]
    with mpmath.workdps(_DPS):     # abs() rounds to the working precision
        ks = sorted((Kink(abs(k.x), k.u, k.what) for k in kinks(law.f, lo, hi) if abs(k.x) < m),
                    key=lambda k: k.x)
        out: list[Kink] = []
        for k in ks:
            if out and abs(k.x - out[-1].x) <= mpmath.mpf(10) ** -30 * k.x:
                continue
            out.append(k)
    return tuple(out)


def first_kinks(law) -> tuple[float, float]:
    """How far from 0 f switches on each side: (right, left) distances, inf where it never does."""
    lo, hi = law.domain
    ks = kinks(law.f, lo, hi)
    right = min((float(k.x) for k in ks if k.x > 0), default=math.inf)
    left = min((float(-k.x) for k in ks if k.x < 0), default=math.inf)
    return right, left


def refine(law, x: mpmath.mpf) -> mpmath.mpf:
    """The odd-part kink at x (as :func:`odd_kinks` gives it) to the current mpmath precision."""
    for k in odd_kinks(law):
        if abs(k.x - x) <= mpmath.mpf(10) ** -(_DPS - 5) * abs(x):
            if mpmath.mp.dps <= _DPS - 5:
                return +k.x
            u_mp = _callable(k.u)
            w = k.x * mpmath.mpf(10) ** -(_DPS - 3)
            for side in (+1, -1):   # the kink of f is at +x or at -x
                r = _bisect(u_mp, side * k.x - w, side * k.x + w)
                if r is not None:
                    return abs(r)
            return +k.x
    return +x


def _bisect(u_mp: Callable, a: mpmath.mpf, b: mpmath.mpf) -> mpmath.mpf | None:
    """The sign change of u in [a, b] to the working precision (None: no sign change there)."""
    ua, ub = finite_value(u_mp, a), finite_value(u_mp, b)
    if ua is None or ub is None or ua == 0 or ub == 0 or (ua > 0) == (ub > 0):
        return None
    return bisect_sign_change(u_mp, a, b, rel=mpmath.mpf(2) ** (4 - mpmath.mp.prec))
