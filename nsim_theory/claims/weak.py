"""SI §4.3.1, the weakly nonlinear regime: Eqs. 17-23 and F_eff ~ sqrt(sigma)."""

from __future__ import annotations

import math
from functools import lru_cache

import mpmath
import sympy as sp

from .. import symbolic as sym
from ..exact import feff_exact
from ..laws import Law, X
from ..symbolic import SIGMA, general_law_expression, weak_series
from ._core import Outcome, claim, numeric, symbolic
from ._tools import DPS, chain, fmt, law, rel, root, zero

_a = {n: sp.Symbol(f"a{n}", real=True) for n in range(2, 12)}
_gen = general_law_expression(11)
# a concrete law of the Eq. 17 form with numbers the derivation never used
_A2, _A3, _A5 = "1.3", "0.7", "0.4"
_POLY = Law("polynomial", a2=1.3, a3=0.7, a5=0.4)


@claim("si.eq17", "SI §4.3.1 Eq. 17", r"f(\delta) = \delta + a_2/2\,\delta^2 + a_3/3\,\delta^3 + \dots  (k_0 = 1)")
def _eq17() -> Outcome:
    # k0 = 1 loses no generality: F_eff of k0*g is k0 * F_eff_g(sigma / k0)
    mu = 50
    g = Law("(exp(mu*x) - 1)/mu", mu=mu)
    worst = 0
    with mpmath.workdps(DPS):
        for s in ("1e-4", "1", "1e4"):
            a = feff_exact(law("exponential"), s, DPS).feff
            b = mu * chain(g, mpmath.mpf(s) / mu).feff
            worst = max(worst, rel(a, b))
    return Outcome("the Taylor form has f'(0) = 1, and scaling k0 out is exact", (
        symbolic("sympy: f'(0) of the Eq. 17 form", sp.diff(_gen, X).subs(X, 0), sp.diff(_gen, X).subs(X, 0) == 1),
        numeric("F_eff of k0*g at sigma equals k0 times F_eff of g at sigma/k0, for exp(50x)-1 = 50 g: "
                "nsim_theory.exact for the left side, the independent route for the right, at sigma = 1e-4, 1, 1e4",
                fmt(worst, 2), worst < 1e-25)))


def _taylor(expr: sp.Expr, printed: sp.Expr, order: int, what: str):
    coeffs = sym.taylor_coefficients(expr, order)
    derived = sum(c * X**i for i, c in enumerate(coeffs))
    return symbolic(f"sympy Taylor expansion of the Eq. 17 law's {what} to O(x^{order + 1})", derived,
                    zero(derived - printed))


def _fit(fn, power: int, expected: str, what: str):
    """(fn(d) - d^0 part) / d^power at d = 1e-8, 1e-10 on the concrete law, against the printed coefficient."""
    with mpmath.workdps(DPS + 10):
        vals = [fn(mpmath.mpf(d)) for d in ("1e-8", "1e-10")]
        err = max(abs(v / mpmath.mpf(expected) - 1) for v in vals)
    return numeric(f"{what} on x + {_A2}/2 x^2 + {_A3}/3 x^3 + {_A5}/5 x^5 by mpmath.diff at delta = 1e-8, 1e-10",
                   f"relative error {fmt(err, 2)}", err < 1e-7)


@claim("si.eq18", "SI §4.3.1 Eq. 18", r"f'(\delta) = 1 + a_2\delta + \dots")
def _eq18() -> Outcome:
    return Outcome("expanding f' of Eq. 17", (
        _taylor(sp.diff(_gen, X), 1 + _a[2] * X, 1, "f'"),
        _fit(lambda d: (mpmath.diff(_POLY.mp.f, d) - 1) / d, 1, _A2, "(f'(delta) - 1)/delta -> a2")))


@claim("si.eq19", "SI §4.3.1 Eq. 19", r"\tilde f(\delta) = \delta + a_3/3\,\delta^3 + \dots")
def _eq19() -> Outcome:
    odd = (_gen - _gen.subs(X, -X)) / 2
    return Outcome("the odd part of Eq. 17 keeps the odd powers", (
        _taylor(odd, X + _a[3] / 3 * X**3, 4, "f~"),
        _fit(lambda d: (_POLY.mp.odd(d) - d) / d**3, 3, str(mpmath.mpf(_A3) / 3), "(f~(delta) - delta)/delta^3 -> a3/3")))


@claim("si.eq20", "SI §4.3.1 Eq. 20", r"\tilde f'(\delta) = 1 + a_3\delta^2 + \dots")
def _eq20() -> Outcome:
    odd = (_gen - _gen.subs(X, -X)) / 2
    return Outcome("differentiating Eq. 19", (
        _taylor(sp.diff(odd, X), 1 + _a[3] * X**2, 3, "f~'"),
        _fit(lambda d: (mpmath.diff(_POLY.mp.odd, d) - 1) / d**2, 2, _A3, "(f~'(delta) - 1)/delta^2 -> a3")))


@claim("si.eq21", "SI §4.3.1 Eq. 21", r"f^{-1}(t) = t - a_2/2\, t^2")
def _eq21() -> Outcome:
    inv = sym.revert_series(sym.taylor_coefficients(_gen, 3), 2)
    derived = sum(c * X**i for i, c in enumerate(inv))
    errs = []
    with mpmath.workdps(DPS):
        for t in ("1e-4", "1e-5"):
            t = mpmath.mpf(t)
            errs.append(rel(root(_POLY.mp.f, t, 0, math.inf), t - mpmath.mpf(_A2) / 2 * t**2))
    # the printed form is good to O(t^2) relative: the error drops 100x per decade
    ok = errs[0] < 1e-7 and 50 < errs[0] / errs[1] < 200
    return Outcome("series reversion of Eq. 17", (
        symbolic("sympy series reversion of Eq. 17 to O(t^3)", derived, zero(derived - (X - _a[2] / 2 * X**2))),
        numeric("mpmath.findroot of f(x) = t at t = 1e-4, 1e-5 against the printed form (relative error O(t^2))",
                ", ".join(fmt(e, 2) for e in errs), ok)))


@claim("si.eq22", "SI §4.3.1 Eq. 22", r"(\tilde f')^{-1}(k) = \sqrt{(k-1)/a_3} + \dots")
def _eq22() -> Outcome:
    k = sp.Symbol("k", positive=True)
    odd = (_gen - _gen.subs(X, -X)) / 2
    lead = sum(c * X**i for i, c in enumerate(sym.taylor_coefficients(sp.diff(odd, X), 2)))
    a3 = sp.Symbol("a3", positive=True)
    sols = [s for s in sp.solve(sp.Eq(lead.subs(_a[3], a3), k), X) if sp.simplify(s.subs({k: 2, a3: 1})) > 0]
    sym_ok = len(sols) == 1 and sp.simplify(sols[0] - sp.sqrt((k - 1) / a3)) == 0
    errs = []
    with mpmath.workdps(DPS):
        for eps in ("1e-6", "1e-8"):
            kk = 1 + mpmath.mpf(eps)
            x = root(lambda y: mpmath.diff(_POLY.mp.odd, y) - 1, kk - 1, 0, math.inf)
            errs.append(rel(x, mpmath.sqrt((kk - 1) / mpmath.mpf(_A3))))
    return Outcome("inverting Eq. 20 to leading order", (
        symbolic("sympy.solve of 1 + a3 x^2 = k (Eq. 20 truncated), positive root", sols, sym_ok),
        numeric("mpmath.findroot of f~'(x) - 1 = k - 1 (f~' by mpmath.diff) at k - 1 = 1e-6, 1e-8: relative error "
                "of the printed leading term, O(k - 1)", ", ".join(fmt(e, 2) for e in errs),
                errs[1] < errs[0] and errs[1] < 1e-7)))


@lru_cache(maxsize=None)
def _general_series(order=sp.Rational(5, 2)):
    return weak_series(None, order)


@claim("si.eq23", "SI §4.3.1 Eq. 23",
       r"F_{eff}(\sigma) = \sqrt{\sigma} + (a_3/3 - a_2/4)\,\sigma^{3/2} + \dots")
def _eq23() -> Outcome:
    terms = _general_series(sp.Rational(3, 2))
    a2, a3 = sp.symbols("a2 a3", positive=True)
    derived = sym.series_expression(terms)
    printed = sp.sqrt(SIGMA) + (a3 / 3 - a2 / 4) * SIGMA ** sp.Rational(3, 2)
    # numeric fits at a2 = a3 = 1 (prefactor 1, so only the 3/2 term differs) and a2 = 2, a3 = 1
    s = mpmath.mpf("1e-12")
    with mpmath.workdps(60):
        c32 = (feff_exact(Law("polynomial", a2=1, a3=1), s, 50).feff - mpmath.sqrt(s)) / s ** mpmath.mpf(1.5)
        lead = feff_exact(Law("polynomial", a2=2, a3=1), s, 50).feff / mpmath.sqrt(s)
    derived_c = float(terms[1].coefficient.subs({a2: 1, a3: 1, sp.Symbol("a5", real=True): 0}))
    fit = f"sigma^(3/2) coefficient {float(c32):.6f} at a2=a3=1, leading prefactor {float(lead):.6f} at a2=2, a3=1"
    return Outcome("the Puiseux series of the general law (sympy, undetermined coefficients) against fits of "
                   f"mpmath F_eff at sigma = 1e-12: printed 3/2-coefficient {1 / 3 - 1 / 4:.6f}, derived "
                   f"{derived_c:.6f}; printed prefactor 1, derived sqrt(a2/a3)", (
                       symbolic("sympy Puiseux series of the general law (undetermined coefficients), against the printed one", derived,
                                zero(derived - printed)),
                       numeric("fit of nsim_theory.exact at sigma = 1e-12 against the printed coefficients", fit,
                               abs(float(c32) - (1 / 3 - 1 / 4)) < 1e-4 and abs(float(lead) - 1) < 1e-4),
                       numeric("the same fit against the derived series", fit,
                               abs(float(c32) - derived_c) < 1e-4 and abs(float(lead) - math.sqrt(2)) < 1e-4,
                               "corrected")),
                   str(derived), {"derived_terms": [t.as_dict() for t in terms]})


@claim("si.4.3.1.sqrt", "SI §4.3.1", "in the weakly nonlinear regime F_eff(sigma) ~ sqrt(sigma)")
def _sqrt_claim() -> Outcome:
    names = ("exponential", "wlc", "powerlaw_buckling", "polynomial")
    powers = {n: str(weak_series(law(n), sp.Rational(1, 2))[0].power) for n in names}
    special = weak_series(Law("x + x**2/2 + x**5/5"), sp.Rational(1, 4))[0].power
    kink = weak_series(Law("powerlaw_buckling", n=3, fb=2), 1)[0].power
    slopes = {}
    with mpmath.workdps(DPS):
        for n in ("exponential", "wlc", "powerlaw_buckling"):
            a, b = (chain(law(n), s).feff for s in ("1e-10", "1e-12"))
            slopes[n] = float(mpmath.log(a / b) / mpmath.log(100))
    return Outcome(f"holds for analytic f with a2, a3 > 0 (f = x + x^2/2 + x^5/5 gives sigma^{special}; a Piecewise "
                   f"law whose f'' jumps at 0, powerlaw_buckling with fb=2, gives sigma^{kink})", (
                       symbolic("sympy: leading power of the weak series", powers,
                                all(p == "1/2" for p in powers.values())),
                       numeric("log-slope of F_eff between sigma = 1e-12 and 1e-10 by the independent route",
                               {n: round(v, 5) for n, v in slopes.items()},
                               all(abs(v - 0.5) < 1e-3 for v in slopes.values()))),
                   details={"leading_powers": powers, "a3_zero_power": str(special), "kink_power": str(kink)})
