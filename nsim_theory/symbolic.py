"""Symbolic derivation of the NSIM chain (SI §4), sympy only.

* :func:`closed_form` — F_eff(sigma), k_lin(sigma), x_eff(sigma) in closed form where
  sympy can invert f and f~', with the branch chosen by checking it (never assumed).
* :func:`weak_series` — the weak-regime expansion of F_eff to any order, for a concrete
  law or for the general law of SI Eq. 17 with symbolic Taylor coefficients. The series
  is a Puiseux series (F_eff ~ sqrt(sigma)), which sympy cannot revert directly; we put
  sigma = t^(2m) and x_eff = t^p y(t) and solve for the regular y(t) by undetermined
  coefficients.
* :func:`strong_regime` — the asymptotic quantities of SI Eqs. 24-38: c, q, alpha, b,
  S(k) and S~(k), each computed by a limit, not assumed.
"""

from __future__ import annotations

import math
import threading
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from typing import NamedTuple

import sympy as sp

from .errors import DomainError, NotInvertibleError
from .forms import TIMER, OutOfTime, alarm_limit, cpu_alarm
from .laws import Law, X, as_law

__all__ = [
    "SIGMA", "K", "general_law_expression", "taylor_coefficients", "revert_series", "weak_series",
    "series_expression", "ClosedForm", "closed_form", "closed_chain", "StrongRegime", "strong_regime",
    "SeriesTerm",
]

SIGMA = sp.Symbol("sigma", positive=True)
K = sp.Symbol("k", positive=True)
_T = sp.Symbol("t", positive=True)


@contextmanager
def _time_limit(seconds: float):
    """Interrupt a sympy call that runs more than ``seconds`` of CPU time (the clock of
    :data:`nsim_theory.forms.TIMER`) with TimeoutError (main thread only; elsewhere no limit).
    The alarm is :func:`nsim_theory.forms.cpu_alarm`: sympy's own ``except Exception`` cannot
    swallow it, and an enclosing limit is re-armed with what is left of it."""
    if threading.current_thread() is not threading.main_thread() or TIMER is None:
        yield
        return
    limit = alarm_limit(seconds)
    try:
        with cpu_alarm(seconds):
            yield
    except OutOfTime:
        raise TimeoutError(f"sympy step ran past {limit:.3g} s CPU") from None


# ---------------------------------------------------------------------------- series
def general_law_expression(max_order: int) -> sp.Expr:
    """SI Eq. 17: x + a2/2 x^2 + a3/3 x^3 + ... + a_N/N x^N with real symbols a_n."""
    return X + sum(sp.Symbol(f"a{n}", real=True) / n * X**n for n in range(2, max_order + 1))


def taylor_coefficients(expr: sp.Expr, n: int) -> list[sp.Expr]:
    """[c0, c1, ..., cn] of the Taylor expansion of ``expr`` in x at 0."""
    if expr.is_polynomial(X):
        poly = sp.Poly(sp.expand(expr), X)
        return [poly.coeff_monomial(X**k) for k in range(n + 1)]
    ser = sp.series(expr, X, 0, n + 1).removeO()
    return [sp.expand(ser).coeff(X, k) for k in range(n + 1)]


def _mul(a: list, b: list, n: int) -> list:
    out = [sp.S.Zero] * (n + 1)
    for i, ai in enumerate(a[: n + 1]):
        if ai == 0:
            continue
        for j, bj in enumerate(b[: n + 1 - i]):
            if bj != 0:
                out[i + j] += ai * bj
    return [sp.expand(c) for c in out]


def _compose(coeffs: list, s: list, n: int) -> list:
    """sum_k coeffs[k] * s^k truncated at order n (s has zero constant term)."""
    out = [sp.S.Zero] * (n + 1)
    power = [sp.S.One] + [sp.S.Zero] * n
    for c in coeffs:
        if c != 0:
            out = [o + c * p for o, p in zip(out, power)]
        power = _mul(power, s, n)
    return [sp.expand(c) for c in out]


def revert_series(coeffs: list, n: int) -> list:
    """Coefficients of g with f(g(u)) = u, given f's coefficients (f(0) = 0, f'(0) != 0)."""
    g = [sp.S.Zero, 1 / coeffs[1]] + [sp.S.Zero] * (n - 1)
    for order in range(2, n + 1):
        residual = _compose(coeffs, g, order)[order]
        g[order] = sp.expand(-residual / coeffs[1])
    return g


class SeriesTerm(NamedTuple):
    """One term ``coefficient * sigma**power`` of the weak-regime series (unpacks as a pair)."""

    power: sp.Rational
    coefficient: sp.Expr

    def as_dict(self) -> dict[str, str]:
        return {"power": str(self.power), "coefficient": str(self.coefficient)}


def _first_nonzero(coeffs: list, start: int, what: str) -> int:
    for i in range(start, len(coeffs)):
        c = sp.simplify(coeffs[i])
        if c != 0:
            return i
    raise NotInvertibleError(what)


def weak_series(law: Law | str | None, order: sp.Rational | int | str = sp.Rational(5, 2),
                *, general_order: int | None = None) -> list[SeriesTerm]:
    """Weak-regime series F_eff(sigma) = sum_j c_j sigma^(p_j) through power ``order``.

    ``law=None`` (or ``"general"``) uses the general law of SI Eq. 17 with symbolic
    coefficients a2, a3, ... (assumed a2 > 0, a3 > 0, the generic case of SI §4.3.1).
    A concrete law uses its tension branch for f, f' and both branches for f~; the
    leading exponent p/(2m) is computed from the first non-vanishing coefficients of
    k_lin - k0 (order p in sigma) and k_nl - k0 (order 2m in x), not assumed to be 1/2.

    Raises NotInvertibleError when the odd part is linear to the order examined and
    DomainError when k_lin < k0 at small stress (the law softens in tension).
    """
    order = sp.Rational(order)
    general = law is None or law == "general"
    if general:
        n_taylor = int(4 * order) + 4
        f_plus = general_law_expression(n_taylor)
        f_minus = f_plus
        a2, a3 = sp.symbols("a2 a3", positive=True)
        assume = {sp.Symbol("a2", real=True): a2, sp.Symbol("a3", real=True): a3}
        f_plus = f_minus = f_plus.subs(assume)
    else:
        law = as_law(law)
        f_plus, f_minus = law.branch(+1), law.branch(-1)
    return _weak_series_cached(sp.srepr(f_plus), sp.srepr(f_minus), order)


_MAX_TAYLOR = 48  # give up on a leading order beyond this (treated as "linear odd part")


def _leading_orders(f_plus: sp.Expr, odd: sp.Expr):
    """(2m, beta, p, alpha_p): k_nl - k0 ~ beta x^(2m), k_lin - k0 ~ alpha_p sigma^p."""
    n = 6
    while True:
        c = taylor_coefficients(f_plus, n)
        d = taylor_coefficients(odd, n + 1)
        dk = [sp.expand((i + 1) * d[i + 1]) for i in range(n + 1)]
        klin = _compose([sp.expand((i + 1) * c[i + 1]) for i in range(n)], revert_series(c, n), n)
        try:
            two_m = _first_nonzero(dk, 1, "")
            p = _first_nonzero(klin, 1, "")
            return two_m, dk[two_m], p, sp.simplify(klin[p])
        except NotInvertibleError:
            if n >= _MAX_TAYLOR:
                if all(sp.simplify(v) == 0 for v in dk[1:]):
                    raise NotInvertibleError(
                        f"the odd part of f is linear to order {n}: k_nl is constant, "
                        "so F_eff does not exist") from None
                raise NotInvertibleError(f"k_lin - k0 vanishes to order {n} in sigma") from None
            n *= 2


@lru_cache(maxsize=64)
def _weak_series_cached(f_plus_s: str, f_minus_s: str, order: sp.Rational) -> list[SeriesTerm]:
    f_plus, f_minus = sp.sympify(f_plus_s), sp.sympify(f_minus_s)
    odd = (f_plus - f_minus.subs(X, -X)) / 2
    two_m, beta, p, alpha_p = _leading_orders(f_plus, odd)
    if alpha_p.is_negative:
        raise DomainError(f"k_lin - k0 = {alpha_p}*sigma^{p} + ... is negative at small stress: the law "
                          "softens under tension there, so NSIM has no answer in the weak regime")
    if beta.is_negative:
        raise NotInvertibleError(f"k_nl - k0 = {beta}*x^{two_m} + ... is negative at small displacement: the "
                                 "probe softens before it stiffens, so F_eff (where it exists: the rising branch, "
                                 "nsim_theory.existence) does not tend to 0 with sigma and has no weak-regime "
                                 "series")
    # F_eff's leading power is p/(2m); terms up to `order` need y(t) to t^N
    N = int(two_m * order) - p
    if N < 0:
        return []
    # Taylor orders needed: k_lin to sigma^(p + N/2m), k_nl to x^(2m + N/p), f~ to x^(N/p + 1)
    n = max(p + N // two_m + 2, two_m + N // p + 2, N // p + 2)
    c = taylor_coefficients(f_plus, n)
    d = taylor_coefficients(odd, n + 1)
    dk = [sp.expand((i + 1) * d[i + 1]) for i in range(n + 1)]
    ginv = revert_series(c, n)
    klin = _compose([sp.expand((i + 1) * c[i + 1]) for i in range(n)], ginv, n)
    y0 = sp.root(alpha_p / beta, two_m)
    # sigma = t^(2m), x = t^p y: sum_j dk[j] t^(p j) y^j = klin(t^(2m)); divide by t^(2m p)
    y = [y0] + [sp.S.Zero] * N
    ys = sp.symbols(f"y1:{N + 1}") if N else ()
    rhs = [sp.S.Zero] * (N + 1)
    for i in range(p, len(klin)):
        j = two_m * i - two_m * p
        if 0 <= j <= N:
            rhs[j] += klin[i]
    for order_t in range(1, N + 1):
        trial = [y0] + [y[i] if i < order_t else (ys[i - 1] if i == order_t else sp.S.Zero)
                        for i in range(1, N + 1)]
        lhs = _lhs_coefficient(dk, trial, p, two_m, order_t)
        sol = sp.solve(sp.Eq(lhs, rhs[order_t]), ys[order_t - 1])
        y[order_t] = sp.simplify(sol[0])
    # F_eff = f~(t^p y) = sum_j d[j] t^(p j) y^j
    total = [sp.S.Zero] * (N + p + 1)
    ypow = [sp.S.One] + [sp.S.Zero] * N
    for j in range(1, len(d)):
        ypow = _mul(ypow, y, N)
        if d[j] == 0 or p * j > N + p:
            continue
        for i, coeff in enumerate(ypow):
            if p * j + i <= N + p:
                total[p * j + i] += d[j] * coeff
    terms = []
    for power_t, coeff in enumerate(total):
        coeff = sp.factor(sp.simplify(coeff))
        if coeff != 0:
            terms.append(SeriesTerm(sp.Rational(power_t, two_m), coeff))
    return [t for t in terms if t.power <= order]


def _lhs_coefficient(dk: list, y: list, p: int, two_m: int, order_t: int) -> sp.Expr:
    """Coefficient of t^order_t in sum_j dk[j] t^(p j - 2m p) y^j (j >= 1)."""
    total = sp.S.Zero
    ypow = [sp.S.One] + [sp.S.Zero] * order_t
    for j in range(1, len(dk)):
        ypow = _mul(ypow, y, order_t)
        if dk[j] == 0:
            continue
        shift = p * j - two_m * p
        if shift < 0:
            continue  # those coefficients vanish by construction of 2m
        if shift <= order_t:
            total += dk[j] * ypow[order_t - shift]
    return total


def series_expression(terms: list[SeriesTerm]) -> sp.Expr:
    """The series as one sympy expression in :data:`SIGMA`."""
    return sp.Add(*[t.coefficient * SIGMA**t.power for t in terms])


# ---------------------------------------------------------------------------- closed form
@dataclass(frozen=True)
class ClosedForm:
    """Closed forms of the NSIM chain as functions of SIGMA (None where sympy has none)."""

    gamma: sp.Expr | None
    k_lin: sp.Expr | None
    x_eff: sp.Expr | None
    feff: sp.Expr | None
    note: str = ""


def _pick_branch(solutions, check, samples=(sp.Rational(1, 10), sp.Integer(3))):
    """The solution that is real, positive and satisfies ``check`` at sample stresses."""
    good = []
    for sol in solutions:
        if sol.has(sp.RootOf, sp.CRootOf):
            continue
        try:
            ok = all(check(sol, s) for s in samples)
        except (TypeError, ValueError, ZeroDivisionError):
            ok = False
        if ok:
            good.append(sol)
    return good[0] if len(good) >= 1 else None


def _solve_for_x(expr: sp.Expr, target: sp.Expr) -> list[sp.Expr]:
    """Candidates x > 0 with expr(x) = target.

    When x enters only through exponentials exp(c x), solve in u = c x (so exp(50 x)
    is not expanded into a degree-100 polynomial in exp(x)).
    """
    u = sp.Symbol("u", positive=True)
    rates = {sp.simplify(e.args[0] / X) for e in expr.atoms(sp.exp) if e.args[0].has(X)}
    rates = {r for r in rates if not r.has(X)}
    scale = min(rates, key=lambda r: abs(float(r))) if rates else sp.S.One
    scaled = sp.expand(expr.subs(X, u / abs(scale)))
    sols = sp.solve(sp.Eq(scaled, target), u)
    return [sp.simplify(sol / abs(scale)) for sol in sols]


def closed_form(law: Law | str, *, seconds: float = 8.0) -> sp.Expr | None:
    """Closed-form F_eff(sigma) in :data:`SIGMA`, or None where sympy finds none."""
    return closed_chain(law, seconds=seconds).feff


def closed_chain(law: Law | str, *, seconds: float = 8.0) -> ClosedForm:
    """Closed forms of every map of the chain where sympy can invert f and f~' (tension side).

    Each inversion takes ``sympy.solve``'s candidates and keeps the one that is real,
    positive and solves the equation at two sample stresses (sympy #23752: the branch
    a series or solve picks is not to be trusted blindly).
    """
    law = as_law(law)
    return _closed_form_cached(law, seconds)


@lru_cache(maxsize=64)
def _closed_form_cached(law: Law, seconds: float) -> ClosedForm:
    f_plus = law.branch(+1)
    odd_plus = (f_plus - law.branch(-1).subs(X, -X)) / 2
    dodd_plus = sp.diff(odd_plus, X)
    if not sp.diff(dodd_plus, X).has(X) and sp.simplify(sp.diff(dodd_plus, X)) == 0:
        return ClosedForm(None, None, None, None, "odd part linear: F_eff does not exist")
    def solves(expr, target):
        def check(sol, s):
            g = sp.N(sol.subs(SIGMA, s), 30)
            if not (g.is_real and g > 0):
                return False
            return abs(sp.N(expr.subs(X, g) - target.subs(SIGMA, s), 30)) < 1e-20 * (1 + abs(sp.N(target.subs(SIGMA, s))))
        return check

    try:
        with _time_limit(seconds):
            gamma = _pick_branch(_solve_for_x(f_plus, SIGMA), solves(f_plus, SIGMA))
            if gamma is None:
                return ClosedForm(None, None, None, None, "sympy found no closed-form f^-1")
            k_lin = sp.simplify(sp.diff(f_plus, X).subs(X, gamma))
            x_eff = _pick_branch(_solve_for_x(dodd_plus, k_lin), solves(dodd_plus, k_lin))
            if x_eff is None:
                return ClosedForm(gamma, k_lin, None, None, "sympy found no closed-form (f~')^-1")
            feff = sp.simplify(odd_plus.subs(X, x_eff))
    except TimeoutError:
        return ClosedForm(None, None, None, None, f"sympy did not finish within {seconds:g} s")
    except NotImplementedError as exc:      # sympy.solve has no algorithm (e.g. x^2 log(1 + x) = sigma)
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "no algorithm"
        return ClosedForm(None, None, None, None, f"sympy.solve cannot invert it: {first}")
    return ClosedForm(gamma, k_lin, x_eff, feff, "")


# ---------------------------------------------------------------------------- strong regime
@dataclass(frozen=True)
class StrongRegime:
    """Asymptotics of SI §4.3.2 for one law, each by a computed limit.

    ``c`` is defined by lim f(-x)/f(x) = -c (the corrected Eq. 25), ``q = (1+c)/2``,
    ``alpha = lim dlog S / dlog k = lim f'^2/(f f'')`` and the NSIM constant
    ``b = lim F_eff/sigma = q^(1-alpha)`` (F_eff = b sigma), and ``A = lim S(k)/k^alpha``:
    0 or oo says S carries a slowly varying factor (``notes`` says so; :attr:`power_law`).
    """

    x_inf: sp.Expr
    stiffness_diverges: bool          # Eq. 24
    c: sp.Expr
    q: sp.Expr
    alpha: sp.Expr
    b: sp.Expr
    S: sp.Expr | None = None          # S(k) = f(f'^-1(k)) where closed form exists
    S_odd: sp.Expr | None = None      # S~(k) = f~(f~'^-1(k))
    notes: list[str] = field(default_factory=list)
    A: sp.Expr | None = None          # lim S(k)/k^alpha = lim f/f'^alpha (None: not determined)

    @property
    def power_law(self) -> bool | None:
        """Whether S(k) ~ A k^alpha with 0 < A < oo (None where the limit was not found)."""
        if self.A is None:
            return None
        return bool(self.A.is_positive and self.A.is_finite)


def _S_closed(value: sp.Expr, slope: sp.Expr) -> sp.Expr | None:
    """value(slope^-1(k)) in closed form, on the branch that is real and positive at large k."""
    for sol in _solve_for_x(slope, K):
        if sol.has(sp.RootOf, sp.CRootOf):
            continue
        v = sp.N(sol.subs(K, 10**6), 30)
        if v.is_real and v > 0:
            return sp.simplify(value.subs(X, sol))
    return None


def strong_regime(law: Law | str, *, seconds: float = 10.0) -> StrongRegime:
    """c, q, alpha, b (and S, S~ in closed form where possible) for ``law``."""
    return _strong_cached(as_law(law), seconds)


@lru_cache(maxsize=64)
def _strong_cached(law: Law, seconds: float) -> StrongRegime:
    hi = law.domain[1]
    x_inf = sp.oo if math.isinf(hi) else sp.nsimplify(hi)
    direction = "-"
    fp, fm = law.branch(+1), law.branch(-1)
    dfp = sp.diff(fp, X)
    d2fp = sp.diff(dfp, X)
    notes: list[str] = []
    with _time_limit(seconds):
        diverges = sp.limit(dfp, X, x_inf, direction) is sp.oo
        ratio = sp.limit(fm.subs(X, -X) / fp, X, x_inf, direction)
        c = sp.simplify(-ratio)
        q = sp.simplify((1 + c) / 2)
        if diverges:
            alpha = sp.simplify(sp.limit(sp.simplify(dfp**2 / (fp * d2fp)), X, x_inf, direction))
            b = sp.simplify(q ** (1 - alpha))
        else:
            alpha = b = sp.nan
            notes.append("f' stays bounded (Eq. 24 fails): there is no strongly nonlinear regime")
    A = None
    if diverges and alpha.is_finite and alpha.is_positive:
        # S(f'(x)) = f(x), so S(k)/k^alpha -> lim f/f'^alpha: 0 or oo means a slowly varying factor
        try:
            with _time_limit(min(3.0, seconds / 2)):
                A = sp.simplify(sp.limit(fp / dfp**alpha, X, x_inf, direction))
        except (TimeoutError, NotImplementedError, ValueError):
            notes.append("A = lim S(k)/k^alpha was not found within the time limit")
        if A is not None and not (A.is_positive and A.is_finite):
            notes.append(f"S(k) is not asymptotically A k^alpha: S(k)/k^alpha -> {A} (a slowly varying factor); "
                         f"F_eff/sigma still tends to b = {b} when S(k)/S(k/q) has a limit, but slowly")
    S = S_odd = None
    try:
        with _time_limit(min(2.0, seconds / 2)):
            S = _S_closed(fp, dfp)
    except (TimeoutError, NotImplementedError):
        notes.append("S(k) has no closed form within the time limit")
    try:
        with _time_limit(min(2.0, seconds / 2)):
            odd = (fp - fm.subs(X, -X)) / 2
            S_odd = _S_closed(odd, sp.diff(odd, X))
    except (TimeoutError, NotImplementedError):
        notes.append("S~(k) has no closed form within the time limit")
    return StrongRegime(x_inf, bool(diverges), c, q, alpha, b, S, S_odd, notes, A)
