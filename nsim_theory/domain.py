"""Where a law is defined: the natural domain of f.

The natural domain is the largest open interval around x = 0 on which f is real, finite
and continuous. It is found from the expression tree, not by sympy's ``continuous_domain``
(which raises NotImplementedError on Piecewise, sign, Heaviside and LambertW, and answers
ImageSets for periodic functions): each node of the parser's whitelist contributes the
*guard* expressions whose zeros are the only places it can stop being real, finite or
continuous (``log(u)``: u; ``tan(u)``: cos(u); ``u**(-1)``: u; ``atanh(u)``: u - 1, u + 1;
a Piecewise condition ``a < b``: a - b; ...). The zeros of the guards nearest 0 on each
side are located numerically (a float64 sign scan, then bisection in mpmath; real roots
of a polynomial guard exactly), and each candidate is kept only where f itself is shown to
break there (a value that is not a finite real number, or one-sided values that do not
settle, or that jump). The cost is bounded: a few vectorised scans and a few dozen mpmath
evaluations per law, no symbolic solving.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import mpmath
import numpy as np
import sympy as sp

from .calculus import NUMPY_MODULES
from .errors import LawError
from .forms import bounded, mp_value
from .parsing import X

__all__ = ["NaturalDomain", "one_sided", "natural_domain", "law_domain", "check_domain", "parse_domain",
           "bisect_sign_change", "compiled_callable", "finite_value", "linear_root", "clear_shape_caches"]

_REACH = 1e8          # guards are scanned out to |x| = _REACH (beyond it a law is taken as defined)
_SCAN = np.logspace(-10, math.log10(_REACH), 1600)


def one_sided(expr: sp.Expr, side: int, values: dict | None = None) -> sp.Expr:
    """expr as it is just right (side=+1) or left (-1) of x = 0: each Abs(u), sign(u),
    Heaviside(u) whose argument vanishes at 0 replaced by its smooth form on that side
    (x*Abs(x) -> x**2 on the right, -x**2 on the left), and each Min/Max whose arguments
    meet at 0 by the one it selects on that side (Min(exp(x), 1) -> 1 on the right), so Taylor
    coefficients and slopes at 0 are those of the branch, not of sympy's average at the kink.
    ``values`` (parameter symbol -> value) decide where the parameters leave it open; the
    result keeps the symbols."""
    probe = sp.Rational(side, 10**30)
    values = values or {}

    def side_sign(u):
        u = u.xreplace(values)
        if u.subs(X, 0) != 0:
            return None
        v = u.subs(X, probe)
        return 1 if v.is_positive else (-1 if v.is_negative else None)

    def fix(e):
        s = side_sign(e.args[0])
        if s is None:
            return e
        if isinstance(e, sp.Abs):
            return s * e.args[0]
        if isinstance(e, sp.sign):
            return sp.Integer(s)
        return sp.Integer(1 if s > 0 else 0)

    def pick(e):
        args = e.args
        if len({a.xreplace(values).subs(X, 0) for a in args}) != 1:
            return e
        vals = [a.xreplace(values).subs(X, probe) for a in args]
        for a, v in zip(args, vals):
            ds = [(w - v) if isinstance(e, sp.Min) else (v - w) for w in vals]
            if all(d.is_nonnegative for d in ds):
                return a
        return e
    expr = expr.replace(lambda e: isinstance(e, (sp.Min, sp.Max)) and e.has(X), pick)
    return expr.replace(lambda e: isinstance(e, (sp.Abs, sp.sign, sp.Heaviside)) and e.args[0].has(X), fix)


@dataclass(frozen=True)
class NaturalDomain:
    """The largest open interval (lo, hi) around 0 where f is real, finite and continuous."""

    lo: float
    hi: float
    why_lo: str = ""      # what happens at lo ("" for -inf)
    why_hi: str = ""
    breaks: tuple = (mpmath.ninf, mpmath.inf)   # the ends at 30 digits (lo, hi rounded inside)
    zeros: tuple = (None, None)      # (guard, its zero at 30 digits) that ends the domain at lo, hi
    params: tuple = ()
    values: tuple = ()

    @property
    def exact(self) -> tuple:
        """The ends as exact numbers where recognised (pi/2 for tan), else the float ends
        (rounded inside the break, so f is finite there); +-oo where unbounded. Computed
        when asked for: a Law with a given domain never needs it."""
        ends = []
        for end, zero in zip(self.interval, self.zeros):
            if math.isinf(end):
                ends.append(sp.oo if end > 0 else -sp.oo)
                continue
            got = _exact_zero(*zero, self.params, self.values) if zero is not None else None
            ends.append(got if got is not None else sp.Rational(end))
        return tuple(ends)

    @property
    def interval(self) -> tuple[float, float]:
        return (self.lo, self.hi)


# ---------------------------------------------------------------------------- guards
def _guards(expr: sp.Expr) -> list[tuple[str, sp.Expr]]:
    """(what, g) pairs: f can only break where some g(x) = 0."""
    out: list[tuple[str, sp.Expr]] = []
    for node in sp.preorder_traversal(expr):
        if not isinstance(node, sp.Basic) or not node.has(X):
            continue
        if isinstance(node, sp.Pow):
            base, exp = node.args
            if exp.has(X) or not (exp.is_integer and exp.is_nonnegative):
                if base.has(X):
                    out.append((f"{base} = 0 in {node}", base))
        elif isinstance(node, sp.log):
            out.append((f"the argument of {node} reaches 0", node.args[0]))
        elif isinstance(node, sp.tan):
            out.append((f"{node} has a pole", sp.cos(node.args[0])))
        elif isinstance(node, sp.acosh):
            out.append((f"the argument of {node} reaches 1", node.args[0] - 1))
        elif isinstance(node, sp.atanh):
            out.append((f"the argument of {node} reaches 1", node.args[0] - 1))
            out.append((f"the argument of {node} reaches -1", node.args[0] + 1))
        elif isinstance(node, sp.LambertW):
            out.append((f"the argument of {node} reaches -1/e", node.args[0] + sp.exp(-1)))
        elif isinstance(node, (sp.sign, sp.Heaviside)):
            out.append((f"{node} jumps", node.args[0]))
        elif isinstance(node, sp.Piecewise):
            for _, cond in node.args:
                for rel in cond.atoms(sp.core.relational.Relational):
                    g = rel.lhs - rel.rhs
                    if g.has(X):
                        out.append((f"the Piecewise condition {rel} switches", g))
        elif isinstance(node, sp.Function) and not isinstance(node, _ENTIRE):
            out.extend((f"{node} may not be defined", a) for a in node.args if a.has(X))
    seen, unique = set(), []
    for what, g in out:
        if g not in seen:
            seen.add(g)
            unique.append((what, g))
    return unique


_ENTIRE = (sp.exp, sp.sinh, sp.cosh, sp.tanh, sp.asinh, sp.sin, sp.cos, sp.atan, sp.Abs, sp.Min, sp.Max)


# ---------------------------------------------------------------------------- the search
def natural_domain(expr: sp.Expr, params: tuple = (), values: tuple = ()) -> NaturalDomain:
    """The natural domain of ``expr`` (in :data:`X`) with the parameters set to ``values``.

    ``values`` are exact sympy numbers (or numbers), one per symbol of ``params``.
    Raises LawError when f is not real, finite and continuous at x = 0 itself.
    """
    values = tuple(sp.nsimplify(v) if not isinstance(v, sp.Basic) else v for v in values)
    if expr.has(sp.zoo, sp.nan, sp.I):
        raise LawError(f"f(x) = {expr} is not a finite real function (it contains "
                       f"{'an imaginary part' if expr.has(sp.I) else 'an undefined value such as 1/0'})")
    guards = _guards_of(expr)
    if not guards:
        return NaturalDomain(-math.inf, math.inf)
    f_mp = _mp_callable(expr, params, values)
    with mpmath.workdps(30):
        at0 = finite_value(f_mp, mpmath.mpf(0))
        if at0 is None:
            raise LawError(f"f(x) = {expr} is not a finite real number at x = 0")
        for d in ("1e-30", "1e-15", "1e-8"):     # a guard whose zero is 0 itself (x**(3/2))
            for s in (+1, -1):
                if finite_value(f_mp, s * mpmath.mpf(d)) is None:
                    raise LawError(f"f(x) = {expr} is not a finite real number at x = {s * float(d):g}: "
                                   "a law must be defined on both sides of x = 0")
        ends = []
        for side in (+1, -1):
            best = (math.inf, "")
            for what, g in guards:
                g_np = _np_callable(g, params, values)
                g_mp = _mp_callable(g, params, values)
                for c in _zeros(g, g_np, g_mp, side, params, values):
                    if abs(c) >= best[0]:
                        break
                    if _breaks(f_mp, c):
                        best = (abs(c), what, (g, c))
                        break
            ends.append(best)
    (hi, why_hi, *at_hi), (lo, why_lo, *at_lo) = ends
    return NaturalDomain(-_inside(lo), _inside(hi), why_lo, why_hi,
                         (-mpmath.mpf(lo) if math.isfinite(lo) else mpmath.ninf,
                          mpmath.mpf(hi) if math.isfinite(hi) else mpmath.inf),
                         (at_lo[0] if at_lo else None, at_hi[0] if at_hi else None), params, values)


@lru_cache(maxsize=512)
def _guards_of(expr: sp.Expr) -> tuple:
    return tuple(_guards(expr))


@lru_cache(maxsize=2048)
def compiled_callable(expr: sp.Expr, params: tuple, module: str) -> Callable:
    return sp.lambdify((X, *params), expr, modules=NUMPY_MODULES if module == "numpy" else module, dummify=True)


def _np_callable(expr, params, values) -> Callable:
    fn = compiled_callable(expr, params, "numpy")
    vals = tuple(float(v) for v in values)
    return lambda x: fn(x, *vals)


def _mp_callable(expr, params, values) -> Callable:
    fn = compiled_callable(expr, params, "mpmath")
    def call(x):
        return fn(x, *(mpmath.mpf(int(v.p)) / int(v.q) if v.is_Rational else mpmath.mpmathify(str(sp.N(v, 40)))
                       for v in values))
    return call


def finite_value(fn: Callable, x) -> mpmath.mpf | None:
    """fn(x) as a finite real mpf, or None (not real, not finite, not evaluable)."""
    try:
        v = fn(x)
    except (ZeroDivisionError, ValueError, OverflowError, TypeError, ArithmeticError):
        return None
    if isinstance(v, (int, float)):
        v = mpmath.mpf(v)
    if isinstance(v, mpmath.mpc):
        v = v.real if v.imag == 0 else None
    if not isinstance(v, mpmath.mpf) or not mpmath.isfinite(v):
        return None
    return v


@lru_cache(maxsize=512)
def linear_root(g: sp.Expr) -> sp.Expr | None:
    """The zero -c0/c1 of a guard linear in x (1 - x/L: L), the parameters as symbols; else None."""
    if not g.is_polynomial(X):
        return None
    try:
        coeffs = sp.Poly(g, X).all_coeffs()
    except sp.PolynomialError:
        return None
    return -coeffs[1] / coeffs[0] if len(coeffs) == 2 else None


def _zeros(g: sp.Expr, g_np: Callable, g_mp: Callable, side: int, params: tuple, values: tuple):
    """Zeros of the guard g on one side of 0 (x = side * t, t > 0), nearest first."""
    found: list[mpmath.mpf] = []
    lin = linear_root(g)       # solved once per shape: the values go into -c0/c1, not into nroots
    if lin is not None:
        r = lin.xreplace(dict(zip(params, values))) if params else lin
        if r.is_number and r.is_real and r.is_finite:
            v = mp_value(r)         # exact, at the working precision (30 digits here)
            return [v] if v * side > 0 else []
    gv = g.xreplace(dict(zip(params, values))) if params else g
    if gv.is_polynomial(X):
        try:
            roots = sp.Poly(gv, X).nroots(n=30)
        except (sp.PolynomialError, mpmath.libmp.NoConvergence, ValueError):
            roots = []
        for r in roots:
            re_, im_ = r.as_real_imag()
            if abs(im_) <= 1e-25 * max(1, abs(re_)) and re_ * side > 0:
                found.append(mpmath.mpf(str(re_)))     # all 30 digits (a float would put sqrt(2) above itself)
        return sorted(found, key=abs)
    xs = side * _SCAN
    with np.errstate(all="ignore"):
        try:
            vals = np.asarray(g_np(xs.copy()), dtype=complex) * np.ones_like(xs)
        except Exception:   # numpy cannot evaluate this guard: scan it with mpmath, coarsely
            vals = np.array([complex(finite_value(g_mp, mpmath.mpf(float(x))))
                             if finite_value(g_mp, mpmath.mpf(float(x))) is not None else complex(np.nan)
                             for x in xs[::16]])
            xs = xs[::16]
    real = np.isfinite(vals) & (np.abs(vals.imag) <= 1e-12 * (1 + np.abs(vals.real)))
    v = np.where(real, vals.real, np.nan)
    a = np.abs(v)
    with np.errstate(invalid="ignore"):
        dip = np.flatnonzero((a[1:-1] < a[:-2]) & (a[1:-1] <= a[2:]) & (a[1:-1] < 0.5 * np.maximum(a[:-2], a[2:])))
    for i in dip[:2] + 1:   # a zero of even order (1 - sin x at pi/2): |g| dips without a sign change
        z = _touch(g_mp, float(xs[i - 1]), float(xs[i + 1]))
        if z is not None:
            found.append(z)
    dips = len(found)
    prev_x, prev_v = 0.0, None
    with mpmath.workdps(30):
        g0 = finite_value(g_mp, mpmath.mpf(0))
    prev_v = float(g0) if g0 is not None else None
    for x, val in zip(xs, v):
        if math.isnan(val):
            # not real or overflowed: the guard's own inner guard decides; bracket here too
            found.append(mpmath.mpf(float(x)) if prev_v is None else _bisect_defined(g_mp, prev_x, float(x)))
            break
        if val == 0:
            found.append(mpmath.mpf(float(x)))
        elif prev_v is not None and prev_v != 0 and (val > 0) != (prev_v > 0):
            found.append(bisect_sign_change(g_mp, prev_x, float(x)))
        prev_x, prev_v = float(x), val
        if len(found) >= dips + 3:
            break
    return sorted(found, key=abs)


def _touch(g_mp: Callable, a: float, b: float) -> mpmath.mpf | None:
    """The minimum of |g| in [a, b] by golden-section search, if g (nearly) vanishes there."""
    a, b = mpmath.mpf(a), mpmath.mpf(b)
    r = (mpmath.sqrt(5) - 1) / 2
    top = max(abs(finite_value(g_mp, a) or 0), abs(finite_value(g_mp, b) or 0))
    for _ in range(150):
        c, d = b - r * (b - a), a + r * (b - a)
        gc, gd = finite_value(g_mp, c), finite_value(g_mp, d)
        if gc is None or gd is None:
            return c if gc is None else d
        if abs(gc) < abs(gd):
            b = d
        else:
            a = c
    m = (a + b) / 2
    gm = finite_value(g_mp, m)
    return m if gm is None or abs(gm) <= mpmath.mpf(10) ** -20 * max(top, 1) else None


def bisect_sign_change(g_mp: Callable, a, b, rel=None) -> mpmath.mpf:
    """A sign change of g in [a, b] (g(a) a number), to ``rel`` relative (default 1e-28; g need
    not be continuous: a pole's sign change is found too)."""
    a, b = mpmath.mpf(a), mpmath.mpf(b)
    rel = mpmath.mpf(10) ** -28 if rel is None else rel
    ga = finite_value(g_mp, a)
    for _ in range(max(200, 4 * mpmath.mp.prec)):
        m = (a + b) / 2
        gm = finite_value(g_mp, m)
        if gm is None or gm == 0:
            return m
        if (gm > 0) == (ga > 0):
            a, ga = m, gm
        else:
            b = m
        if abs(b - a) <= rel * max(abs(a), abs(b)):
            break
    return (a + b) / 2


def _bisect_defined(g_mp: Callable, a: float, b: float) -> mpmath.mpf:
    """Where g stops being a finite real number between a (defined) and b (not)."""
    a, b = mpmath.mpf(a), mpmath.mpf(b)
    for _ in range(200):
        m = (a + b) / 2
        if finite_value(g_mp, m) is None:
            b = m
        else:
            a = m
        if abs(b - a) <= mpmath.mpf(10) ** -28 * abs(b):
            break
    return b


def _breaks(f_mp: Callable, c: mpmath.mpf) -> bool:
    """Whether f stops being real, finite or continuous at c (one-sided values at c +- delta)."""
    scale = max(mpmath.mpf(1), abs(c))
    deltas = [scale * mpmath.mpf(10) ** -k for k in (6, 10, 14)]
    sides = {}
    for s in (+1, -1):
        vals = [finite_value(f_mp, c + s * d) for d in deltas]
        if any(v is None for v in vals):
            return True
        sides[s] = vals
    noise = mpmath.mpf(10) ** -22 * (1 + max(abs(v) for vs in sides.values() for v in vs))
    settle = []
    for s, (v1, v2, v3) in sides.items():
        e1, e2 = abs(v1 - v2), abs(v2 - v3)
        if e2 > noise and e2 > mpmath.mpf("0.3") * e1:
            return True      # the one-sided values do not settle: a pole or a log
        settle.append(e2)
    gap = abs(sides[1][2] - sides[-1][2])
    return bool(gap > noise and gap > 10 * sum(settle))      # a jump


def _exact_zero(g: sp.Expr, c: mpmath.mpf, params: tuple, values: tuple) -> sp.Expr | None:
    """The zero c (30 digits) of the guard g as an exact number (pi/2 for cos(x)), or None.

    Candidates: the shortest decimal of c (an end typed as a parameter, 1 - x/L with L = 0.735),
    then, for a guard with transcendental functions, :func:`sympy.nsimplify` against pi and e,
    then the zeros :func:`sympy.solve` finds (sqrt(2)*log(1 + pi/2) for cos(exp(x/sqrt(2)) - 1),
    which nsimplify misses); one is accepted only where sympy shows g vanishes there exactly, so
    a wrong one never is. Each search is time-limited; an end not recognised stays the float.
    """
    lin = linear_root(g)       # 1 - x/L: the zero is L itself, exact (no recognition needed)
    if lin is not None:
        r = lin.xreplace(dict(zip(params, values))) if params else lin
        if r.is_number and r.is_finite and r.is_real:
            return r
    gv = g.xreplace(dict(zip(params, values))) if params else g
    with mpmath.workdps(30):
        text = mpmath.nstr(c, 28)

    def vanishes(cand) -> bool:
        v = gv.subs(X, cand)
        if v == 0:
            return True
        with mpmath.workdps(60):   # a candidate off by 1e-28 is told apart here, without simplify
            near = finite_value(_mp_callable(g, params, values), mp_value(cand))
        return near is not None and abs(near) < mpmath.mpf(10) ** -50 and bool(sp.simplify(v) == 0)

    def recognise():
        rational = sp.Rational(text)
        if vanishes(rational):
            return rational
        transcendental = gv.has(sp.cos, sp.sin, sp.tan, sp.exp, sp.log)
        cand = sp.nsimplify(text, [sp.pi, sp.E] if transcendental else [], tolerance=sp.Rational(1, 10**24))
        return cand if close(cand) and vanishes(cand) else None

    def close(cand) -> bool:
        return bool(cand.is_number and cand.is_real
                    and abs(float(cand) - float(c)) <= 1e-20 * max(1.0, abs(float(c))))

    def solved():
        return next((r for r in sp.solve(gv, X) if close(r) and vanishes(r)), None)
    got = bounded(recognise, seconds=0.5, what="exact domain end")
    if got.ok and got.value is not None:
        return got.value
    if gv.is_polynomial(X) or not gv.has(sp.cos, sp.sin, sp.tan, sp.exp, sp.log):
        return None
    got = bounded(solved, seconds=1.0, what="exact domain end (solve)")
    return got.value if got.ok else None


def _inside(t: float) -> float:
    """|end| as a float just inside the open interval (rounded towards 0)."""
    if not math.isfinite(t):
        return math.inf
    v = float(t)
    return math.nextafter(v, 0.0) if v > t else v


# ---------------------------------------------------------------------------- user domains
def check_domain(given: tuple[float, float], natural: NaturalDomain, expr: sp.Expr) -> None:
    """Raise LawError unless the given domain lies inside the natural one."""
    lo, hi = given
    # compared with the break at 30 digits: an end given at the break itself (the worm-like
    # chain's L) is accepted even where its float lies an ulp beyond the rounded-inside hi
    b_lo, b_hi = natural.breaks
    tol = mpmath.mpf(10) ** -25
    if mpmath.mpf(hi) > b_hi * (1 + tol):
        raise LawError(f"f(x) = {expr} is not defined on the whole domain ({lo:g}, {hi:g}): "
                       f"at x = {natural.hi:.17g} {natural.why_hi}; use a domain inside "
                       f"({natural.lo:.17g}, {natural.hi:.17g})")
    if mpmath.mpf(lo) < b_lo * (1 + tol):
        raise LawError(f"f(x) = {expr} is not defined on the whole domain ({lo:g}, {hi:g}): "
                       f"at x = {natural.lo:.17g} {natural.why_lo}; use a domain inside "
                       f"({natural.lo:.17g}, {natural.hi:.17g})")


def parse_domain(text: str) -> tuple[float, float]:
    """``"LO,HI"`` (``inf``/``-inf`` allowed, e.g. ``-inf,1``) as a pair of floats."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        if len(parts) != 2:
            raise ValueError
        lo, hi = (float(p) for p in parts)
    except ValueError:
        raise LawError(f"a domain is LO,HI with numbers (inf allowed), e.g. -inf,1; got {text!r}") from None
    if math.isnan(lo) or math.isnan(hi) or not lo < 0 < hi:
        raise LawError(f"the domain must contain x = 0 in its interior, got ({lo}, {hi})")
    return lo, hi


def law_domain(expr: sp.Expr, params: tuple, values: tuple,
               given: tuple[float, float] | None) -> tuple[tuple[float, float], "tuple | NaturalDomain"]:
    """The domain a Law gets, as floats, and what its ends stand for exactly: for ``given``
    (after checking it lies inside the natural domain) the ends as typed (0.3 is 3/10); else
    the natural domain, whose :attr:`NaturalDomain.exact` says (on demand)."""
    natural = natural_domain(expr, params, values)
    if given is None:
        return natural.interval, natural
    try:
        check_domain(given, natural, expr)
    except LawError:        # say it with the values put in (only then: the substitution is not free)
        check_domain(given, natural, expr.xreplace(dict(zip(params, values))) if params else expr)
    return given, tuple(sp.oo * (1 if v > 0 else -1) if math.isinf(v) else sp.Rational(repr(float(v))) for v in given)


def clear_shape_caches() -> None:
    """Forget this module's per-shape cache (the zeros of linear guards): a cold start, for benchmarks."""
    linear_root.cache_clear()
