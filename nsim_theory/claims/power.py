"""SI §4.3.3, power-law asymptotics: Eqs. 36-38 and the alphas of the exponential and the WLC."""

from __future__ import annotations


import mpmath
import sympy as sp

from ..laws import X
from ..symbolic import K
from ._core import Outcome, claim, numeric, symbolic
from ._tools import DPS, STRONG, S, fmt, large_ks, law, mp, root, strong
from .strong import log_slope

_MU = sp.Integer(50)


def _fitted_A(lw, alpha, decade: int = 12):
    k = large_ks(lw, (decade,))[0]
    return S(lw, k)[0] / k**alpha


@claim("si.eq36", "SI §4.3.3 Eq. 36", r"f'^{-1}(k) \sim f^{-1}(A k^\alpha)")
def _eq36() -> Outcome:
    # exp(mu x) - 1: S(k) = k/mu - 1, so A = 1/mu, alpha = 1; f'^-1(k) = log(k/mu)/mu, f^-1(y) = log(1+y)/mu
    lim = sp.limit(sp.log(K / _MU) / sp.log(1 + K / _MU), K, sp.oo)
    rows = {}
    with mpmath.workdps(DPS):
        for name in ("exponential", "powerlaw_buckling", "quintic"):
            lw = law(name)
            alpha = mp(strong(name).alpha)
            A = _fitted_A(lw, alpha)
            k = large_ks(lw, (11,))[0]
            rows[name] = S(lw, k)[1] / root(lw.mp.f, A * k**alpha, 0, lw.mp_end("hi"))
    return Outcome("S(f'(x)) = f(x) with S = A k^alpha gives x = f^-1(A f'(x)^alpha)", (
        symbolic("sympy limit of f'^-1(k) / f^-1(k/mu) for exp(mu x) - 1 (A = 1/mu, alpha = 1)", lim, lim == 1),
        numeric("f'^-1(k) / f^-1(A k^alpha) at k = 1e11 k0 (A fitted at 1e12 k0), mpmath.findroot for both",
                {n: fmt(r, 6) for n, r in rows.items()}, all(abs(r - 1) < 1e-2 for r in rows.values()))))


@claim("si.eq37", "SI §4.3.3 Eq. 37", r"f'(x) \sim [f(x)/A]^{1/\alpha}")
def _eq37() -> Outcome:
    f = sp.exp(_MU * X) - 1
    lim = sp.limit(sp.diff(f, X) / (f * _MU), X, sp.oo)
    rows = {}
    with mpmath.workdps(DPS):
        for name in STRONG:
            lw = law(name)
            alpha = mp(strong(name).alpha)
            A = _fitted_A(lw, alpha)
            s1, x1 = S(lw, large_ks(lw, (10,))[0])
            rows[name] = mpmath.diff(lw.mp.f, x1) / (s1 / A) ** (1 / alpha)
    return Outcome("inverting S(f'(x)) = f(x) for f'", (
        symbolic("sympy limit of f' / (f/A)^(1/alpha) for exp(mu x) - 1 (A = 1/mu, alpha = 1)", lim, lim == 1),
        numeric("f'(x)/(f(x)/A)^(1/alpha) at f'(x) = 1e10 k0 (f' by mpmath.diff, A fitted at 1e12 k0)",
                {n: fmt(r, 5) for n, r in rows.items()}, all(abs(r - 1) < 1e-2 for r in rows.values()))))


def alpha_of(expr: sp.Expr, x_inf) -> sp.Expr:
    return sp.simplify(sp.limit(sp.diff(expr, X) ** 2 / (expr * sp.diff(expr, X, 2)), X, x_inf, "-"))


def _alpha_numeric(expr: sp.Expr, x_inf) -> float:
    """f'^2/(f f'') by mpmath.diff, 1e-12 from a finite x_inf or at x = 1e12."""
    fn = sp.lambdify(X, expr, "mpmath")
    with mpmath.workdps(DPS):
        x = mpmath.mpf(10) ** 12 if x_inf is sp.oo else mp(x_inf) - mpmath.mpf(10) ** -12
        d1, d2 = mpmath.diff(fn, x, 1), mpmath.diff(fn, x, 2)
        return float(d1**2 / (fn(x) * d2))


@claim("si.eq38", "SI §4.3.3 Eq. 38",
       r"f \sim x^{\alpha/(1-\alpha)} (0<\alpha<1);\ \exp(\mu x) (\alpha=1);\ (x_\infty-x)^{-\alpha/(\alpha-1)} (\alpha>1)")
def _eq38() -> Outcome:
    one = sp.Integer(1)
    forms_printed, forms_fixed = {}, {}
    for a in (sp.Rational(2, 3), sp.Rational(3, 4)):
        forms_printed[a] = (X ** (a / (1 - a)), sp.oo)
        forms_fixed[a] = ((one - X) ** (-a / (1 - a)), one)
    for a in (sp.Rational(3, 2), sp.Integer(2)):
        forms_printed[a] = ((one - X) ** (-a / (a - 1)), one)
        forms_fixed[a] = (X ** (a / (a - 1)), sp.oo)
    sym_p = {str(a): alpha_of(*v) for a, v in forms_printed.items()}
    sym_f = {str(a): alpha_of(*v) for a, v in forms_fixed.items()}
    num_p = {str(a): _alpha_numeric(*v) for a, v in forms_printed.items()}
    num_f = {str(a): _alpha_numeric(*v) for a, v in forms_fixed.items()}
    exp_alpha = alpha_of(sp.exp(3 * X), sp.oo)
    exp_num = _alpha_numeric(sp.exp(3 * X), sp.oo)

    def same(d):
        return all(abs(float(v) - float(sp.Rational(a))) < 1e-6 for a, v in d.items())
    return Outcome("alpha of each printed form should be the alpha it is listed for; the two power-law cases "
                   "are swapped", (
                       symbolic("sympy limit of f'^2/(f f'') of each printed form (and exp(3x))",
                                {**sym_p, "exp": exp_alpha}, same(sym_p) and exp_alpha == 1),
                       numeric("f'^2/(f f'') by mpmath.diff 1e-12 from x_inf (or at 1e12), printed forms",
                               {a: f"{v:.6f}" for a, v in {**num_p, "exp": exp_num}.items()},
                               same(num_p) and abs(exp_num - 1) < 1e-6),
                       symbolic("the same limit, power-law cases swapped", sym_f, same(sym_f), "corrected"),
                       numeric("the same evaluation, power-law cases swapped", {a: f"{v:.6f}" for a, v in num_f.items()},
                               same(num_f), "corrected")),
                   r"f \sim (x_\infty - x)^{-\alpha/(1-\alpha)} (0<\alpha<1);\ \exp(\mu x) (\alpha=1);"
                   r"\ x^{\alpha/(\alpha-1)} (\alpha>1)", {"printed": {a: str(v) for a, v in sym_p.items()},
                                                          "corrected": {a: str(v) for a, v in sym_f.items()}})


@claim("si.4.3.3.exponential", "SI §4.3.3", "exponential stiffening has alpha = 1")
def _alpha_exp() -> Outcome:
    a = strong("exponential").alpha
    slope = log_slope(law("exponential"))
    return Outcome("alpha = lim f'^2/(f f'') = 1 for exp(50x) - 1", (
        symbolic("sympy limit of f'^2/(f f'')", a, a == 1),
        numeric("log-slope of S between 1e10 k0 and 1e12 k0 (independent route)", f"{slope:.6f}",
                abs(slope - 1) < 1e-3)))


@claim("si.4.3.3.wlc", "SI §4.3.3", "the worm-like chain model has alpha = 2")
def _alpha_wlc() -> Outcome:
    a = strong("wlc").alpha
    slope = log_slope(law("wlc"))
    return Outcome("f ~ (1-x)^-2/4 and f' ~ (1-x)^-3/2, so S ~ k^(2/3): alpha = 2/3, not 2", (
        symbolic("sympy limit of f'^2/(f f'')", a, a == 2),
        numeric("log-slope of S between 1e10 k0 and 1e12 k0 (independent route)", f"{slope:.5f}",
                abs(slope - 2) < 1e-2),
        symbolic("sympy limit of f'^2/(f f''), against 2/3", a, a == sp.Rational(2, 3), "corrected"),
        numeric("log-slope of S, against 2/3", f"{slope:.5f}", abs(slope - 2 / 3) < 1e-3, "corrected")),
                   r"\alpha_{WLC} = 2/3")


@claim("si.4.3.3.iff", "SI §4.3.3",
       "F_eff becomes exactly proportional to sigma in the strong regime iff S is asymptotically a power law")
def _iff() -> Outcome:
    from .regular import iff_outcome
    return iff_outcome()
