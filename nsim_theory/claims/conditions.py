"""SI §4.3, the conditions for NSIM: odd laws, a nonlinear odd part, the even k_nl."""

from __future__ import annotations

import mpmath
import sympy as sp

from ..errors import NotInvertibleError
from ..exact import feff_exact
from ..laws import Law, X
from ._core import Outcome, claim, numeric, symbolic
from ._tools import DPS, ODD_GENERIC, chain, f_, fmt, law, rel, x_, zero

# odd laws the derivation never saw (not in the catalog)
_ODD = ("cubic", "sinh(x)", "x + x**5/5", "x*(1 + x**2)**(1/3)")


@claim("si.4.3.odd", "SI §4.3", "if f is odd, F_eff(sigma) = sigma for all sigma")
def _odd_law() -> Outcome:
    generic = zero(((f_(x_) - (-f_(x_))) / 2) - f_(x_))
    worst_lib = worst_ind = 0
    with mpmath.workdps(DPS):
        for expr in _ODD:
            lw = law(expr) if expr == "cubic" else Law(expr)
            for s in ("1e-6", "1", "1e6"):
                worst_lib = max(worst_lib, rel(feff_exact(lw, s, DPS).feff, mpmath.mpf(s)))
                worst_ind = max(worst_ind, rel(chain(lw, s).feff, mpmath.mpf(s)))
    return Outcome("odd f has f~ = f, so the chain f o f'^-1 o f' o f^-1 collapses to the identity", (
        symbolic("sympy: f~ - f for f(-x) = -f(x) (generic f)", "residual 0", generic),
        numeric(f"|F_eff/sigma - 1| on {', '.join(_ODD)} at sigma = 1e-6, 1, 1e6: nsim_theory.exact / "
                "independent route (mpmath.findroot + mpmath.diff)", f"{fmt(worst_lib, 2)} / {fmt(worst_ind, 2)}",
                max(worst_lib, worst_ind) < 1e-25)))


@claim("si.4.3.nonlinear_odd", "SI §4.3",
       "f must have a nonlinear odd component; otherwise k_nl is constant and no inference is possible")
def _nonlinear_odd() -> Outcome:
    lw = Law("x + x**2/2")
    const = sp.simplify(sp.diff(lw.dodd, X)) == 0
    try:
        feff_exact(lw, "0.5", 20)
        raised = False
    except NotInvertibleError:
        raised = True
    with mpmath.workdps(DPS):
        k_nl = [mpmath.diff(lw.mp.odd, mpmath.mpf(x)) for x in ("0.1", "1", "10")]
        k_lin = mpmath.diff(lw.mp.f, mpmath.mpf("0.5"))
    spread = max(abs(k - 1) for k in k_nl)
    return Outcome("f = x + x^2/2: k_nl is 1 everywhere while k_lin = 1 + gamma, so no x_eff exists", (
        symbolic("sympy: d k_nl/dx for f = x + x^2/2", sp.diff(lw.dodd, X), const),
        numeric("mpmath.diff of f~ at x = 0.1, 1, 10 (all 1) against k_lin(0.5) by mpmath.diff; and "
                "nsim_theory.exact raises NotInvertibleError", f"|k_nl - 1| <= {fmt(spread, 2)}, "
                f"k_lin = {fmt(k_lin, 6)}, raised = {raised}", spread < 1e-25 and k_lin > 1.4 and raised)))


@claim("si.4.3.even_knl", "SI §4.3", "f~' is even, so it is invertible only on R+ (F and -F are indistinguishable)")
def _even_knl() -> Outcome:
    d = sp.diff(ODD_GENERIC, x_)
    worst = 0
    with mpmath.workdps(DPS):
        for name in ("powerlaw_buckling", "wlc", "exponential"):
            lw = law(name)
            for x in ("0.05", "0.3", "0.7"):
                x = mpmath.mpf(x)
                worst = max(worst, rel(mpmath.diff(lw.mp.odd, -x), mpmath.diff(lw.mp.odd, x)))
    return Outcome("k_nl(-x) = k_nl(x)", (
        symbolic("sympy: f~'(-x) - f~'(x) (generic f)", "residual 0", zero(d.subs(x_, -x_) - d)),
        numeric("mpmath.diff of f~ at +-x, x = 0.05, 0.3, 0.7, on buckling (Piecewise), wlc, exponential",
                fmt(worst, 2), worst < 1e-25)))
