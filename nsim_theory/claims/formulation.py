"""SI §4.2, the formulation of NSIM: Eqs. 8-16 (11-14 restate 3-7)."""

from __future__ import annotations

from functools import lru_cache

import mpmath
import sympy as sp

from .. import symbolic as sym
from ..exact import feff_exact
from ..laws import X
from ..symbolic import SIGMA
from . import model
from ._core import REGISTRY, Outcome, claim, numeric, symbolic
from ._tools import DPS, STRONG, chain, chain_points, fmt, law, rel


@lru_cache(maxsize=None)
def _points():
    return chain_points()


@lru_cache(maxsize=None)
def _closed(name: str = "exponential"):
    return sym.closed_chain(law(name))


def _closed_residual(expr_of) -> sp.Expr:
    """A symbolic identity on the closed-form chain of the exponential law, simplified."""
    cf, lw = _closed(), law("exponential")
    return sp.simplify(expr_of(cf, lw))


def _agreement(what: str, pick) -> tuple[float, str]:
    worst = max(rel(pick(lib), pick(ind)) for _, _, lib, ind in _points())
    return worst, f"{what}: library (nsim_theory.exact) vs independent route, 3 laws x 3 stresses"


_INDEPENDENT = ("mpmath.findroot (Anderson, bracketed) for f^-1 and k_nl^-1, mpmath.diff for f' and f~'; "
                "against nsim_theory.exact (bracketed Newton on symbolic derivatives)")


@claim("si.eq8", "SI §4.2 Eq. 8", r"k_{lin}(\gamma) = k_{nl}(x_{eff}(\gamma))")
def _eq8() -> Outcome:
    res = _closed_residual(lambda cf, lw: sp.diff(lw.odd, X).subs(X, cf.x_eff) - cf.k_lin)
    with mpmath.workdps(DPS):
        ind = max(rel(mpmath.diff(law(n).mp.odd, p.x_eff), p.k_lin) for n, _, _, p in _points())
        lib = max(rel(mpmath.diff(law(n).mp.odd, p.x_eff), p.k_lin) for n, _, p, _ in _points())
    return Outcome("x_eff is where the probe's stiffness equals the local one", (
        symbolic("sympy: k_nl(x_eff(sigma)) - k_lin(sigma) on the closed-form chain of exp(50x)-1", res, res == 0),
        numeric("mpmath.diff of f~ at x_eff, from the independent route and from nsim_theory.exact, against "
                "k_lin (3 laws x 3 stresses)", f"{fmt(ind, 2)} / {fmt(lib, 2)}", max(ind, lib) < 1e-20)))


@claim("si.eq9", "SI §4.2 Eq. 9", r"x_{eff}(\gamma) = k_{nl}^{-1}(k_{lin}(\gamma))")
def _eq9() -> Outcome:
    # k_nl is even (Eq. 7), so the inverse is taken on x >= 0: it exists where k_nl increases there
    bad = []
    with mpmath.workdps(20):
        for name in STRONG:
            lw = law(name)
            top = min(lw.odd_domain[1], 10.0)
            xs = [mpmath.mpf(top) * i / 100 for i in range(1, 100)]
            ks = [mpmath.diff(lw.mp.odd, x) for x in xs]
            if any(b <= a for a, b in zip(ks, ks[1:])):
                bad.append(name)
    worst, _ = _agreement("x_eff", lambda p: p.x_eff)
    pos = sp.Symbol("p", positive=True)
    signs = {}
    for name in ("exponential", "polynomial", "quintic"):
        lw = law(name)
        odd = (lw.branch(+1) - lw.branch(-1).subs(X, -X)) / 2
        signs[name] = sp.simplify(sp.diff(odd, X, 2).subs(X, pos)).is_positive
    return Outcome("k_nl is increasing on x > 0, so its inverse exists there and is what x_eff is (for any law: "
                   "the one solution of k_nl = k_lin where there is exactly one; k_nl may dip, wiggle or jump "
                   "at a kink, nsim_theory.existence.FEFF_EXISTS)", (
        symbolic("sympy: d k_nl/dx = f~'' is positive for every x > 0 (assumption-based sign) for the analytic "
                 "laws exponential, polynomial, quintic", signs, all(signs.values())),
        numeric("k_nl by mpmath.diff increasing on 99 points of (0, min(x_max, 10)) for " + ", ".join(STRONG),
                "increasing" if not bad else f"not for {bad}", not bad),
        numeric("x_eff: " + _INDEPENDENT, fmt(worst, 2), worst < 1e-20)))


@claim("si.eq10", "SI §4.2 Eq. 10", r"F_{eff}(\sigma) = F_{ref}(k_{nl}^{-1}(k_{lin}(\gamma(\sigma))))")
def _eq10() -> Outcome:
    res = _closed_residual(lambda cf, lw: cf.feff - sp.sqrt(SIGMA * (SIGMA + 2)))
    worst = 0
    with mpmath.workdps(DPS + 5):
        for s in ("1e-6", "1", "1e4"):
            p = feff_exact(law("exponential"), s, DPS)
            worst = max(worst, rel(p.feff, mpmath.sqrt(p.sigma * (p.sigma + 2))))
    ind, _ = _agreement("F_eff", lambda p: p.feff)
    return Outcome("the chain sigma -> gamma -> k -> x_eff -> F reproduces the hand-derived sqrt(sigma(sigma+2)) "
                   "of exp(50x)-1", (
                       symbolic("sympy closed-form chain of exp(50x)-1 minus sqrt(sigma(sigma+2)), derived by hand",
                                res, res == 0),
                       numeric("nsim_theory.exact at sigma = 1e-6, 1, 1e4 against sqrt(sigma(sigma+2))",
                               fmt(worst, 2), worst < 1e-25),
                       numeric("F_eff: " + _INDEPENDENT, fmt(ind, 2), ind < 1e-20)))


def _restatement(of: str, checks) -> Outcome:
    return Outcome(f"restates Eq. {of}; the same derivation and checks", tuple(checks))


@claim("si.eq11", "SI §4.2 Eq. 11", r"\sigma(\gamma) = f(\gamma)")
def _eq11() -> Outcome:
    s = model.energy_conjugate_stress()
    return _restatement("3", [symbolic("sympy: dU/dgamma of the two half-springs", s, sp.simplify(s - sp.Function("f")(
        sp.Symbol("gamma", real=True))) == 0), model.stress_check()])


@claim("si.eq12", "SI §4.2 Eq. 12", r"k_{lin}(\gamma) = f'(\gamma)")
def _eq12() -> Outcome:
    return _restatement("6", [model.k_lin_symbolic(), model.k_lin_numeric()])


@claim("si.eq13", "SI §4.2 Eq. 13", r"F_{ref}(x) = [f(x) - f(-x)]/2 = \tilde f(x)")
def _eq13() -> Outcome:
    five = REGISTRY["si.eq5"].check()
    return _restatement("5", five.checks)


@claim("si.eq14", "SI §4.2 Eq. 14", r"k_{nl}(x) = \tilde f'(x)")
def _eq14() -> Outcome:
    return _restatement("7", [model.k_nl_symbolic(), model.k_nl_numeric()])


def _closed_vs_exact(name: str) -> float:
    fn = sp.lambdify(SIGMA, _closed(name).feff, "mpmath")
    with mpmath.workdps(DPS + 10):
        return max(rel(fn(mpmath.mpf(s)), feff_exact(law(name), s, DPS).feff) for s in ("1e-3", "1", "1e3"))


@claim("si.eq15", "SI §4.2 Eq. 15", r"F_{eff} = \tilde f \circ (\tilde f')^{-1} \circ f' \circ f^{-1}")
def _eq15() -> Outcome:
    names = ("exponential", "powerlaw_buckling")
    forms = {n: _closed(n).feff for n in names}
    errs = {n: _closed_vs_exact(n) for n in names if forms[n] is not None}
    with mpmath.workdps(DPS):
        q = [(feff_exact(law("quintic"), s, DPS).feff, chain(law("quintic"), s).feff) for s in ("1e-2", "1e2")]
    quintic = max(rel(a, b) for a, b in q)
    return Outcome("the composition, in closed form where sympy inverts and by two root finders elsewhere", (
        symbolic("sympy.solve composes the four maps in closed form (branch checked at two stresses)",
                 "; ".join(f"{n}: {forms[n]}" for n in names), all(v is not None for v in forms.values())),
        numeric("the closed forms, lambdified, against nsim_theory.exact at sigma = 1e-3, 1, 1e3",
                "; ".join(f"{n} {fmt(e, 2)}" for n, e in errs.items()), len(errs) == 2 and max(errs.values()) < 1e-20),
        numeric("quintic (no closed form): nsim_theory.exact against the independent route at 1e-2, 1e2",
                fmt(quintic, 2), quintic < 1e-20)),
        details={n: str(f) for n, f in forms.items()})


@claim("si.eq16", "SI §4.2 Eq. 16", r"\sigma \to \gamma \to k_{lin} \sim k_{nl} \to x_{eff} \to F_{eff}")
def _eq16() -> Outcome:
    cf = _closed()
    lw = law("exponential")
    arrows = [sp.simplify(lw.f.subs(X, cf.gamma) - SIGMA), sp.simplify(sp.diff(lw.f, X).subs(X, cf.gamma) - cf.k_lin),
              sp.simplify(lw.odd.subs(X, cf.x_eff) - cf.feff)]
    worst = max(max(rel(lib.gamma, ind.gamma), rel(lib.k_lin, ind.k_lin), rel(lib.x_eff, ind.x_eff),
                    rel(lib.feff, ind.feff)) for _, _, lib, ind in _points())
    return Outcome("each arrow of the schematic is the map it names", (
        symbolic("sympy: f(gamma(sigma)) - sigma, f'(gamma) - k_lin, f~(x_eff) - F_eff on the closed chain of "
                 "exp(50x)-1", arrows, all(a == 0 for a in arrows)),
        numeric("every arrow (gamma, k_lin, x_eff, F_eff): " + _INDEPENDENT, fmt(worst, 2), worst < 1e-20)))
