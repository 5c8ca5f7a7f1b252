"""SI §4.1, the two-spring model: Eqs. 3-7."""

from __future__ import annotations

import mpmath
import sympy as sp

from ._core import Check, Outcome, claim, numeric, symbolic
from ._tools import DPS, F_PRINTED, ODD_GENERIC, energy, f_, fmt, g_, law, rel, t_, x_, zero

# (law, gamma, x) points away from the kinks at 0 of the Piecewise laws
_POINTS = [("powerlaw_buckling", "0.3", "0.1"), ("wlc", "0.4", "0.25"), ("exponential", "0.02", "0.01"),
           ("powerlaw_buckling", "-0.2", "0.05")]


def energy_conjugate_stress() -> sp.Expr:
    """sigma = dU/dgamma for the two half-springs (law f/2 each) both stretched by gamma."""
    U = 2 * sp.Integral(f_(t_) / 2, (t_, 0, g_))
    return sp.diff(U, g_).doit()


def _two_spring_energy(name: str):
    """U(gamma, x) = [E(gamma + x) + E(gamma - x)]/2 with E = integral of f by quadrature."""
    E = energy(law(name))
    return lambda g, x: (E(g + x) + E(g - x)) / 2


def stress_check() -> Check:
    """sigma = dU/dgamma at x = 0 by finite differences of the quadrature energy, against f(gamma)."""
    worst = 0
    with mpmath.workdps(DPS):
        for name, g, _ in _POINTS:
            U = _two_spring_energy(name)
            worst = max(worst, rel(mpmath.diff(lambda gg: U(gg, 0), mpmath.mpf(g)), law(name).mp.f(mpmath.mpf(g))))
    return numeric("mpmath.diff of the mpmath.quad energy of the two half-springs, 4 (law, gamma) points "
                   "incl. compression of the Piecewise buckling law", fmt(worst, 2), worst < 1e-20)


@claim("si.eq3", "SI §4.1 Eq. 3", r"\sigma(\gamma) = f(\gamma)")
def _eq3() -> Outcome:
    sigma = energy_conjugate_stress()
    return Outcome("sigma = dU/dgamma of the two half-springs (energy of f/2 each) is f(gamma); it is twice "
                   "the tension f(gamma)/2 each half-spring carries, a convention that rescales b and a but not "
                   "the proportionality", (
                       symbolic("sympy: d/dgamma of U = 2 * integral_0^gamma f/2", sigma, zero(sigma - f_(g_))),
                       stress_check()), details={"dU_dgamma": str(sigma)})


def force_check(printed) -> Check:
    """dU/dx by finite differences of the quadrature energy, against ``printed(law, g, x)``."""
    worst = 0
    with mpmath.workdps(DPS):
        for name, g, x in _POINTS:
            U = _two_spring_energy(name)
            g, x = mpmath.mpf(g), mpmath.mpf(x)
            worst = max(worst, rel(mpmath.diff(lambda xx: U(g, xx), x), printed(law(name), g, x)))
    return worst


@claim("si.eq4", "SI §4.1 Eq. 4", r"F(x,\gamma) = [f(\gamma+x) - f(\gamma-x)]/2")
def _eq4() -> Outcome:
    U = (sp.Integral(f_(t_), (t_, 0, g_ + x_)) + sp.Integral(f_(t_), (t_, 0, g_ - x_))) / 2
    worst = force_check(lambda lw, g, x: (lw.mp.f(g + x) - lw.mp.f(g - x)) / 2)
    return Outcome("the probe force is dU/dx of the two half-springs' energy", (
        symbolic("sympy: d/dx of [E(gamma+x) + E(gamma-x)]/2, E' = f (generic f)", "residual 0",
                 zero(sp.diff(U, x_) - F_PRINTED)),
        numeric("mpmath.diff of the mpmath.quad energy at 4 (law, gamma, x) points, against Eq. 4",
                fmt(worst, 2), worst < 1e-20)))


@claim("si.eq5", "SI §4.1 Eq. 5", r"F_{ref}(x) = F(x, 0) = [f(x) - f(-x)]/2 = \tilde f(x)")
def _eq5() -> Outcome:
    ok = zero(F_PRINTED.subs(g_, 0) - ODD_GENERIC) and zero(ODD_GENERIC.subs(x_, -x_) + ODD_GENERIC)
    worst = 0
    with mpmath.workdps(DPS):
        for name, _, x in _POINTS:
            U = _two_spring_energy(name)
            x = mpmath.mpf(x)
            worst = max(worst, rel(mpmath.diff(lambda xx: U(0, xx), x), law(name).mp.odd(x)))
    return Outcome("F(x,0) is the odd part of f, which is odd", (
        symbolic("sympy: Eq. 4 at gamma = 0 minus [f(x) - f(-x)]/2, and its parity (generic f)", "residual 0", ok),
        numeric("mpmath.diff of the quadrature energy at gamma = 0 against the library's f~ (Law.mp.odd, built "
                "from both branches)", fmt(worst, 2), worst < 1e-20)))


@claim("si.eq6", "SI §4.1 Eq. 6", r"k_{lin}(\gamma) = \partial_x F(0,\gamma) = f'(\gamma)")
def _eq6() -> Outcome:
    return Outcome("d/dx of Eq. 4 at x = 0 is f'(gamma)", (k_lin_symbolic(), k_lin_numeric()))


def k_lin_symbolic():
    d = sp.diff(F_PRINTED, x_).subs(x_, 0) - sp.diff(f_(g_), g_)
    return symbolic("sympy: d/dx of Eq. 4 at x = 0 minus f'(gamma) (generic f)", "residual 0", zero(d))


def k_lin_numeric():
    worst = 0
    with mpmath.workdps(DPS):
        for name, g, _ in _POINTS:
            lw, g = law(name), mpmath.mpf(g)
            dF = mpmath.diff(lambda xx: (lw.mp.f(g + xx) - lw.mp.f(g - xx)) / 2, 0)
            worst = max(worst, rel(dF, lw.mp.df(g)))
    return numeric("mpmath.diff of Eq. 4 at x = 0 against the lambdified symbolic f' (Law.mp.df)",
                   fmt(worst, 2), worst < 1e-20)


def k_nl_symbolic():
    dF = sp.diff(F_PRINTED, x_).subs(g_, 0)
    middle = (sp.diff(f_(x_), x_) + sp.diff(f_(x_), x_).subs(x_, -x_)) / 2
    ok = zero(dF - sp.diff(ODD_GENERIC, x_)) and zero(sp.diff(ODD_GENERIC, x_) - middle.doit())
    return symbolic("sympy: d/dx of Eq. 4 at gamma = 0, [f'(x) + f'(-x)]/2 and d f~/dx (generic f)",
                    "residuals 0", ok)


def k_nl_numeric():
    worst = 0
    with mpmath.workdps(DPS):
        for name, _, x in _POINTS:
            lw, x = law(name), mpmath.mpf(x)
            dF = mpmath.diff(lambda xx: (lw.mp.f(xx) - lw.mp.f(-xx)) / 2, x)
            worst = max(worst, rel(dF, lw.mp.dodd(x)), rel((lw.mp.df(x) + lw.mp.df(-x)) / 2, lw.mp.dodd(x)))
    return numeric("mpmath.diff of Eq. 4 at gamma = 0 and [f'(x) + f'(-x)]/2 against Law.mp.dodd",
                   fmt(worst, 2), worst < 1e-20)


@claim("si.eq7", "SI §4.1 Eq. 7", r"k_{nl}(x) = \partial_x F(x,0) = [f'(x) + f'(-x)]/2 = \tilde f'(x)")
def _eq7() -> Outcome:
    return Outcome("d/dx of Eq. 4 at gamma = 0 is the derivative of the odd part", (k_nl_symbolic(), k_nl_numeric()))
