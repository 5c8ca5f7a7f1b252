"""Every numbered equation and claim of SI §4 (and main-text Eq. 1) as a checkable object.

Each :class:`Claim` carries the statement as printed and a ``check`` that derives it
(sympy) and tests it against an independent numeric computation (mpmath root finding
through :mod:`nsim_theory.exact`). The verdict is computed from those two results:

* ``holds``     — the printed statement survives both checks;
* ``corrected`` — it does not, and a derived correct form (``correct_form``) does;
* ``fails``     — it does not and no correct form is offered;
* ``undecided`` — the checks could not decide (the evidence says why).

Nothing here types a verdict in: :func:`verdict_from` maps the checks' booleans to it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable, Iterable

import mpmath
import sympy as sp

from . import symbolic
from .errors import NotInvertibleError, NsimError
from .exact import feff_exact, invert_increasing
from .laws import Law, X
from .symbolic import SIGMA, general_law_expression, strong_regime, weak_series

__all__ = ["Claim", "Verdict", "REGISTRY", "verify", "verdict_from", "VERDICTS"]

VERDICTS = ("holds", "fails", "corrected", "undecided")


@dataclass(frozen=True)
class Outcome:
    """What a check found: the printed form's fate, a correct form if needed, evidence."""

    printed_ok: bool | None
    evidence: str
    corrected_ok: bool | None = None
    correct_form: str | None = None
    details: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Verdict:
    id: str
    source: str
    statement: str
    verdict: str
    correct_form: str | None
    evidence: str
    details: dict
    seconds: float

    def as_dict(self) -> dict:
        return {"id": self.id, "source": self.source, "statement": self.statement,
                "verdict": self.verdict, "correct_form": self.correct_form,
                "evidence": self.evidence, "details": self.details,
                "seconds": round(self.seconds, 3)}


@dataclass(frozen=True)
class Claim:
    id: str
    source: str
    statement: str
    check: Callable[[], Outcome]

    def verify(self) -> Verdict:
        start = time.perf_counter()
        try:
            out = self.check()
        except (NsimError, ArithmeticError, ValueError, TimeoutError) as exc:
            out = Outcome(None, f"the check could not run: {type(exc).__name__}: {exc}")
        return Verdict(self.id, self.source, self.statement, verdict_from(out),
                       out.correct_form, out.evidence, out.details, time.perf_counter() - start)


def verdict_from(out: Outcome) -> str:
    """The verdict implied by a check's outcome (the only place verdicts are made)."""
    if out.printed_ok is True:
        return "holds"
    if out.printed_ok is False:
        return "corrected" if out.corrected_ok and out.correct_form else "fails"
    return "undecided"


REGISTRY: dict[str, Claim] = {}


def claim(id: str, source: str, statement: str):
    def register(fn: Callable[[], Outcome]) -> Callable[[], Outcome]:
        if id in REGISTRY:
            raise ValueError(f"claim {id} registered twice")
        REGISTRY[id] = Claim(id, source, statement, fn)
        return fn
    return register


def verify(ids: Iterable[str] | None = None,
           progress: Callable[[Verdict], None] | None = None) -> list[Verdict]:
    """Check the claims ``ids`` (default: all, in the paper's order)."""
    chosen = list(REGISTRY) if ids is None else list(ids)
    unknown = [i for i in chosen if i not in REGISTRY]
    if unknown:
        raise KeyError(f"unknown claim id(s) {unknown}; known: {', '.join(REGISTRY)}")
    out = []
    for cid in chosen:
        v = REGISTRY[cid].verify()
        out.append(v)
        if progress is not None:
            progress(v)
    return out


# ============================================================================ shared tools
_DPS = 30
_f = sp.Function("f")
_g, _x, _t, _k = sp.symbols("gamma x t k", real=True)
_F_printed = (_f(_g + _x) - _f(_g - _x)) / 2          # Eq. 4
_odd_generic = (_f(_x) - _f(-_x)) / 2                   # Eq. 5


def _zero(expr: sp.Expr) -> bool:
    return sp.simplify(sp.expand(expr.doit())) == 0


@lru_cache(maxsize=None)
def _law(name: str) -> Law:
    return Law(name)


# laws with a strongly nonlinear regime, one of each kind of asymptotics
_STRONG = ("exponential", "wlc", "powerlaw_buckling", "polynomial", "quintic")


def _mp(value) -> mpmath.mpf:
    return mpmath.mpmathify(sp.N(value, _DPS + 10).__str__()) if isinstance(value, sp.Basic) else mpmath.mpmathify(value)


def _S(law: Law, k, odd: bool = False):
    """S(k) = f(f'^-1(k)) or S~(k) = f~(f~'^-1(k)), by mpmath root finding."""
    lo, hi = law.odd_domain if odd else (0.0, law.domain[1])
    g, dg, val = (law.mp.dodd, law.mp.d2odd, law.mp.odd) if odd else (law.mp.df, law.mp.d2f, law.mp.f)
    top = mpmath.inf if math.isinf(hi) else mpmath.mpf(hi)
    x = invert_increasing(g, dg, mpmath.mpf(k), 0, top, what="S(k)")
    return val(x), x


def _large_ks(law: Law, decades=(8, 10, 12)):
    return [mpmath.mpf(law.k0) * mpmath.mpf(10) ** d for d in decades]


def _fmt(x, n=6) -> str:
    return mpmath.nstr(x, n) if isinstance(x, mpmath.mpf) else str(x)


def _rel(a, b):
    return abs(a - b) / abs(b) if b != 0 else abs(a)


# ============================================================================ §4.1 model
def _energy_conjugate_stress() -> sp.Expr:
    """sigma = dU/dgamma for the two half-springs (law f/2 each) both stretched by gamma."""
    U = 2 * sp.Integral(_f(_t) / 2, (_t, 0, _g))
    return sp.diff(U, _g).doit()


@claim("si.eq3", "SI §4.1 Eq. 3", r"\sigma(\gamma) = f(\gamma)")
def _eq3() -> Outcome:
    sigma = _energy_conjugate_stress()
    ok = _zero(sigma - _f(_g))
    return Outcome(ok, "sigma = dU/dgamma of the two half-springs (energy of f/2 each) is f(gamma), symbolic; "
                   "it is twice the tension f(gamma)/2 each half-spring carries, a convention that rescales b "
                   "and a but not the proportionality", details={"dU_dgamma": str(sigma)})


@claim("si.eq4", "SI §4.1 Eq. 4", r"F(x,\gamma) = [f(\gamma+x) - f(\gamma-x)]/2")
def _eq4() -> Outcome:
    # force = dU/dx of the two half-springs' energy U = [E(gamma+x) + E(gamma-x)]/2, E' = f
    U = (sp.Integral(_f(_t), (_t, 0, _g + _x)) + sp.Integral(_f(_t), (_t, 0, _g - _x))) / 2
    ok_generic = _zero(sp.diff(U, _x) - _F_printed)
    law = _law("powerlaw_buckling")
    gam, xx = sp.Rational(3, 10), sp.Rational(1, 10)
    E = law.energy
    num = sp.diff((E.subs(X, gam + X) + E.subs(X, gam - X)) / 2, X).subs(X, xx)
    printed = (law.f.subs(X, gam + xx) - law.f.subs(X, gam - xx)) / 2
    err = abs(float(sp.N(num - printed, 30)))
    return Outcome(ok_generic and err < 1e-25,
                   f"dU/dx of the two-spring energy equals Eq. 4 symbolically; on powerlaw_buckling at "
                   f"gamma=0.3, x=0.1 the energy route differs by {err:.1e}")


@claim("si.eq5", "SI §4.1 Eq. 5", r"F_{ref}(x) = F(x, 0) = [f(x) - f(-x)]/2 = \tilde f(x)")
def _eq5() -> Outcome:
    ok = _zero(_F_printed.subs(_g, 0) - _odd_generic) and _zero(_odd_generic.subs(_x, -_x) + _odd_generic)
    return Outcome(ok, "F(x,0) is the odd part of f, which is odd (symbolic, generic f)")


@claim("si.eq6", "SI §4.1 Eq. 6", r"k_{lin}(\gamma) = \partial_x F(0,\gamma) = f'(\gamma)")
def _eq6() -> Outcome:
    ok = _zero(sp.diff(_F_printed, _x).subs(_x, 0) - sp.diff(_f(_g), _g))
    return Outcome(ok, "d/dx of Eq. 4 at x = 0 is f'(gamma) (symbolic, generic f)")


@claim("si.eq7", "SI §4.1 Eq. 7", r"k_{nl}(x) = \partial_x F(x,0) = [f'(x) + f'(-x)]/2 = \tilde f'(x)")
def _eq7() -> Outcome:
    dF = sp.diff(_F_printed, _x).subs(_g, 0)
    middle = (sp.diff(_f(_x), _x) + sp.diff(_f(_x), _x).subs(_x, -_x)) / 2
    ok = _zero(dF - sp.diff(_odd_generic, _x)) and _zero(
        sp.diff(_odd_generic, _x) - middle.doit())
    return Outcome(ok, "d/dx of Eq. 4 at gamma = 0 is the derivative of the odd part (symbolic, generic f)")


# ============================================================================ §4.2 formulation
def _chain_points(names=("exponential", "wlc", "powerlaw_buckling"), sigmas=("1e-3", "1", "1e3")):
    return [(n, s, feff_exact(_law(n), s, _DPS)) for n in names for s in sigmas]


@claim("si.eq8", "SI §4.2 Eq. 8", r"k_{lin}(\gamma) = k_{nl}(x_{eff}(\gamma))")
def _eq8() -> Outcome:
    with mpmath.workdps(_DPS):
        worst = max(_rel(_law(n).mp.dodd(p.x_eff), p.k_lin) for n, _, p in _chain_points())
    return Outcome(worst < 1e-25, f"k_nl(x_eff) reproduces k_lin to {_fmt(worst, 2)} (relative) on 3 laws x 3 stresses")


@claim("si.eq9", "SI §4.2 Eq. 9", r"x_{eff}(\gamma) = k_{nl}^{-1}(k_{lin}(\gamma))")
def _eq9() -> Outcome:
    # k_nl is even (Eq. 7), so the inverse is taken on x >= 0; check it is increasing there
    bad = []
    for name in _STRONG:
        law = _law(name)
        top = min(law.odd_domain[1], 10.0)
        xs = [top * (i / 200) for i in range(1, 200)]
        with mpmath.workdps(20):
            if any(law.mp.d2odd(mpmath.mpf(x)) <= 0 for x in xs):
                bad.append(name)
    return Outcome(not bad, "k_nl is increasing on x > 0 for " + ", ".join(n for n in _STRONG if n not in bad) +
                   " (so its inverse exists there)" + (f"; not for {bad}" if bad else ""))


@claim("si.eq10", "SI §4.2 Eq. 10", r"F_{eff}(\sigma) = F_{ref}(k_{nl}^{-1}(k_{lin}(\gamma(\sigma))))")
def _eq10() -> Outcome:
    # closed form of the exponential law: F_eff = sqrt(sigma (sigma + 2)) derived by hand
    worst = 0
    with mpmath.workdps(_DPS + 5):
        for s in ("1e-6", "1", "1e4"):
            p = feff_exact(_law("exponential"), s, _DPS)
            ref = mpmath.sqrt(p.sigma * (p.sigma + 2))
            worst = max(worst, _rel(p.feff, ref))
    return Outcome(worst < 1e-25, f"the chain sigma -> gamma -> k -> x_eff -> F reproduces the hand-derived "
                   f"sqrt(sigma(sigma+2)) of exp(50x)-1 to {_fmt(worst, 2)}")


def _restatement(of: str, lhs: sp.Expr, rhs: sp.Expr) -> Outcome:
    return Outcome(_zero(lhs - rhs), f"restates Eq. {of} (symbolic identity)")


@claim("si.eq11", "SI §4.2 Eq. 11", r"\sigma(\gamma) = f(\gamma)")
def _eq11() -> Outcome:
    return _restatement("3", _energy_conjugate_stress(), _f(_g))


@claim("si.eq12", "SI §4.2 Eq. 12", r"k_{lin}(\gamma) = f'(\gamma)")
def _eq12() -> Outcome:
    return _restatement("6", sp.diff(_F_printed, _x).subs(_x, 0), sp.diff(_f(_g), _g))


@claim("si.eq13", "SI §4.2 Eq. 13", r"F_{ref}(x) = [f(x) - f(-x)]/2 = \tilde f(x)")
def _eq13() -> Outcome:
    return _restatement("5", _F_printed.subs(_g, 0), _odd_generic)


@claim("si.eq14", "SI §4.2 Eq. 14", r"k_{nl}(x) = \tilde f'(x)")
def _eq14() -> Outcome:
    return _restatement("7", sp.diff(_F_printed, _x).subs(_g, 0), sp.diff(_odd_generic, _x))


def _closed_form_check(name: str) -> tuple[float, str]:
    cf = symbolic.closed_chain(_law(name))
    if cf.feff is None:
        return math.nan, cf.note
    fn = sp.lambdify(SIGMA, cf.feff, "mpmath")
    worst = 0
    with mpmath.workdps(_DPS + 10):
        for s in ("1e-3", "1", "1e3"):
            worst = max(worst, _rel(fn(mpmath.mpf(s)), feff_exact(_law(name), s, _DPS).feff))
    return float(worst), str(cf.feff)


@claim("si.eq15", "SI §4.2 Eq. 15", r"F_{eff} = \tilde f \circ (\tilde f')^{-1} \circ f' \circ f^{-1}")
def _eq15() -> Outcome:
    res = {n: _closed_form_check(n) for n in ("exponential", "powerlaw_buckling")}
    ok = all(err < 1e-20 for err, _ in res.values())
    return Outcome(ok, "sympy's closed-form composition agrees with mpmath root finding: " +
                   "; ".join(f"{n} {err:.1e}" for n, (err, _) in res.items()),
                   details={n: form for n, (_, form) in res.items()})


@claim("si.eq16", "SI §4.2 Eq. 16", r"\sigma \to \gamma \to k_{lin} \sim k_{nl} \to x_{eff} \to F_{eff}")
def _eq16() -> Outcome:
    worst = 0
    with mpmath.workdps(_DPS):
        for name, _, p in _chain_points():
            law = _law(name)
            worst = max(worst, _rel(law.mp.f(p.gamma), p.sigma), _rel(law.mp.df(p.gamma), p.k_lin),
                        _rel(law.mp.odd(p.x_eff), p.feff))
    return Outcome(worst < 1e-25, f"each arrow of the schematic is the map it names (max residual {_fmt(worst, 2)})")


# ============================================================================ §4.3 conditions
@claim("si.4.3.odd", "SI §4.3", "if f is odd, F_eff(sigma) = sigma for all sigma")
def _odd_law() -> Outcome:
    law = _law("cubic")
    with mpmath.workdps(_DPS):
        worst = max(_rel(feff_exact(law, s, _DPS).feff, mpmath.mpf(s)) for s in ("1e-6", "1", "1e6"))
    # generic: for odd f, f~ = f, so the chain is f o f'^-1 o f' o f^-1 = identity
    generic = _zero(((_f(_x) - (-_f(_x))) / 2) - _f(_x))
    return Outcome(generic and worst < 1e-25,
                   f"odd f has f~ = f so the chain collapses to the identity; cubic law: |F_eff/sigma - 1| <= {_fmt(worst, 2)}")


@claim("si.4.3.nonlinear_odd", "SI §4.3",
       "f must have a nonlinear odd component; otherwise k_nl is constant and no inference is possible")
def _nonlinear_odd() -> Outcome:
    law = Law("x + x**2/2")
    try:
        feff_exact(law, "0.5", 20)
        raised = False
    except NotInvertibleError:
        raised = True
    const = not sp.diff(law.dodd, X).has(X) and sp.simplify(sp.diff(law.dodd, X)) == 0
    return Outcome(raised and const, "f = x + x^2/2 has f~' = 1 (constant) and F_eff raises NotInvertibleError")


@claim("si.4.3.even_knl", "SI §4.3", "f~' is even, so it is invertible only on R+ (F and -F are indistinguishable)")
def _even_knl() -> Outcome:
    d = sp.diff(_odd_generic, _x)
    return Outcome(_zero(d.subs(_x, -_x) - d), "f~'(-x) = f~'(x) for generic f (symbolic)")


# ---------------------------------------------------------------------------- weak regime
_a = {n: sp.Symbol(f"a{n}", real=True) for n in range(2, 12)}
_gen = general_law_expression(11)


@claim("si.eq17", "SI §4.3.1 Eq. 17", r"f(\delta) = \delta + a_2/2\,\delta^2 + a_3/3\,\delta^3 + \dots  (k_0 = 1)")
def _eq17() -> Outcome:
    # k0 = 1 loses no generality: F_eff of k0*g is k0 * F_eff_g(sigma / k0)
    mu = 50
    g = Law("(exp(mu*x) - 1)/mu", mu=mu)
    worst = 0
    with mpmath.workdps(_DPS):
        for s in ("1e-4", "1", "1e4"):
            a = feff_exact(_law("exponential"), s, _DPS).feff
            b = mu * feff_exact(g, mpmath.mpf(s) / mu, _DPS).feff
            worst = max(worst, _rel(a, b))
    ok = _zero(sp.diff(_gen, X).subs(X, 0) - 1)
    return Outcome(ok and worst < 1e-25, f"the Taylor form has f'(0) = 1; scaling k0 out is exact: "
                   f"F_eff[k0 g](sigma) = k0 F_eff[g](sigma/k0) to {_fmt(worst, 2)} for exp(50x)-1")


def _taylor_claim(expr: sp.Expr, printed: sp.Expr, order: int, what: str) -> Outcome:
    coeffs = symbolic.taylor_coefficients(expr, order)
    derived = sum(c * X**i for i, c in enumerate(coeffs))
    ok = _zero(derived - printed)
    return Outcome(ok, f"{what}: Taylor expansion of the Eq. 17 law to O(x^{order}) is {derived}")


@claim("si.eq18", "SI §4.3.1 Eq. 18", r"f'(\delta) = 1 + a_2\delta + \dots")
def _eq18() -> Outcome:
    return _taylor_claim(sp.diff(_gen, X), 1 + _a[2] * X, 1, "f'")


@claim("si.eq19", "SI §4.3.1 Eq. 19", r"\tilde f(\delta) = \delta + a_3/3\,\delta^3 + \dots")
def _eq19() -> Outcome:
    odd = (_gen - _gen.subs(X, -X)) / 2
    return _taylor_claim(odd, X + _a[3] / 3 * X**3, 4, "f~")


@claim("si.eq20", "SI §4.3.1 Eq. 20", r"\tilde f'(\delta) = 1 + a_3\delta^2 + \dots")
def _eq20() -> Outcome:
    odd = (_gen - _gen.subs(X, -X)) / 2
    return _taylor_claim(sp.diff(odd, X), 1 + _a[3] * X**2, 3, "f~'")


@claim("si.eq21", "SI §4.3.1 Eq. 21", r"f^{-1}(t) = t - a_2/2\, t^2")
def _eq21() -> Outcome:
    coeffs = symbolic.taylor_coefficients(_gen, 3)
    inv = symbolic._revert(coeffs, 2)
    derived = sum(c * X**i for i, c in enumerate(inv))
    # independent: mpmath root of f(x) = t for a numeric law, against the printed form
    law = Law("polynomial", a2=1.3, a3=0.7)
    t = mpmath.mpf("1e-4")
    with mpmath.workdps(_DPS):
        root = invert_increasing(law.mp.f, law.mp.df, t, 0, mpmath.inf, what="f^-1")
        printed = t - mpmath.mpf("1.3") / 2 * t**2
        rel = _rel(root, printed)
    ok = _zero(derived - (X - _a[2] / 2 * X**2)) and rel < 1e-7
    return Outcome(ok, f"series reversion gives {derived} + O(t^3); numeric root at t=1e-4 differs from the printed "
                   f"form by {_fmt(rel, 2)} = O(t^2)")


@claim("si.eq22", "SI §4.3.1 Eq. 22", r"(\tilde f')^{-1}(k) = \sqrt{(k-1)/a_3} + \dots")
def _eq22() -> Outcome:
    law = Law("polynomial", a2=1.3, a3=0.7, a5=0.4)
    errs = []
    with mpmath.workdps(_DPS):
        for eps in ("1e-6", "1e-8"):
            k = 1 + mpmath.mpf(eps)
            root = invert_increasing(law.mp.dodd, law.mp.d2odd, k, 0, mpmath.inf, what="k_nl^-1")
            errs.append(_rel(root, mpmath.sqrt((k - 1) / mpmath.mpf("0.7"))))
    # leading order: relative error O(k - 1)
    ok = errs[1] < errs[0] and errs[1] < 1e-7
    return Outcome(ok, f"relative error of the printed leading term: {_fmt(errs[0], 2)} at k-1=1e-6, "
                   f"{_fmt(errs[1], 2)} at 1e-8 (O(k-1), as a leading-order statement should be)")


@lru_cache(maxsize=None)
def _general_series(order=sp.Rational(5, 2)):
    return weak_series(None, order)


@claim("si.eq23", "SI §4.3.1 Eq. 23",
       r"F_{eff}(\sigma) = \sqrt{\sigma} + (a_3/3 - a_2/4)\,\sigma^{3/2} + \dots")
def _eq23() -> Outcome:
    terms = _general_series(sp.Rational(3, 2))
    a2, a3 = sp.symbols("a2 a3", positive=True)
    derived = symbolic.series_expression(terms)
    printed = sp.sqrt(SIGMA) + (a3 / 3 - a2 / 4) * SIGMA ** sp.Rational(3, 2)
    printed_ok = _zero(derived - printed)
    # independent check of both at a2 = a3 = 1, a5 = 0 (prefactor 1, so only the 3/2 term differs)
    law = Law("polynomial", a2=1, a3=1)
    s = mpmath.mpf("1e-12")
    with mpmath.workdps(60):
        p = feff_exact(law, s, 50)
        c32 = (p.feff - mpmath.sqrt(s)) / s ** mpmath.mpf(1.5)
    printed_c = 1 / 3 - 1 / 4
    derived_c = float(terms[1].coefficient.subs({a2: 1, a3: 1, sp.Symbol("a5", real=True): 0}))
    # and the leading prefactor on a law with a2 != a3
    law2 = Law("polynomial", a2=2, a3=1)
    with mpmath.workdps(60):
        lead = feff_exact(law2, s, 50).feff / mpmath.sqrt(s)
    corrected_ok = abs(float(c32) - derived_c) < 1e-4 and abs(float(lead) - math.sqrt(2)) < 1e-4
    return Outcome(printed_ok, f"mpmath: sigma^(3/2) coefficient {float(c32):.6f} for a2=a3=1 (printed "
                   f"{printed_c:.6f}, derived {derived_c:.6f}); leading prefactor {float(lead):.6f} for a2=2, a3=1 "
                   "(printed 1, derived sqrt(a2/a3) = 1.414214)",
                   corrected_ok, str(derived), {"derived_terms": [t.as_dict() for t in terms]})


@claim("si.4.3.1.sqrt", "SI §4.3.1", "in the weakly nonlinear regime F_eff(sigma) ~ sqrt(sigma)")
def _sqrt_claim() -> Outcome:
    powers = {}
    for name in ("exponential", "wlc", "powerlaw_buckling", "polynomial"):
        powers[name] = str(weak_series(_law(name), sp.Rational(1, 2))[0].power)
    # the exceptions the generic assumption excludes: a3 = 0, and f'' jumping at 0
    special = weak_series(Law("x + x**2/2 + x**5/5"), sp.Rational(1, 4))[0].power
    kink = weak_series(Law("powerlaw_buckling", n=3, fb=2), 1)[0].power
    # numeric log-slope on the exponential law
    with mpmath.workdps(_DPS):
        a, b = (feff_exact(_law("exponential"), s, 25).feff for s in ("1e-10", "1e-12"))
        slope = mpmath.log(a / b) / mpmath.log(100)
    ok = all(p == "1/2" for p in powers.values()) and abs(float(slope) - 0.5) < 1e-3
    return Outcome(ok, f"leading power 1/2 for {', '.join(powers)}; mpmath log-slope {float(slope):.5f} on exp(50x)-1; "
                   f"holds for analytic f with a2, a3 > 0 (f = x + x^2/2 + x^5/5 gives sigma^{special}; "
                   f"a Piecewise law whose f'' jumps at 0, powerlaw_buckling with fb=2, gives sigma^{kink})",
                   details={"leading_powers": powers, "a3_zero_power": str(special), "kink_power": str(kink)})


# ---------------------------------------------------------------------------- strong regime
@lru_cache(maxsize=None)
def _strong(name: str):
    return strong_regime(_law(name))


@claim("si.eq24", "SI §4.3.2 Eq. 24", r"\lim_{x \to x_\infty} f'(x) = \infty  (excludes linear and softening laws)")
def _eq24() -> Outcome:
    diverging = {n: _strong(n).stiffness_diverges for n in _STRONG}
    soft = strong_regime(Law("x/(1 + x)", domain=(-0.9, math.inf))).stiffness_diverges
    lin = strong_regime(_law("linear")).stiffness_diverges
    ok = all(diverging.values()) and not soft and not lin
    return Outcome(ok, f"f' diverges for {', '.join(n for n, d in diverging.items() if d)}; not for the linear "
                   "law nor the softening x/(1+x), as stated", details={"diverges": diverging})


@claim("si.eq25", "SI §4.3.2 Eq. 25", r"\lim_{x\to x_\infty} f(x)/f(-x) = -c,\ c = 0 \text{ for a buckling material}")
def _eq25() -> Outcome:
    law = _law("powerlaw_buckling")
    fp, fm = law.branch(+1), law.branch(-1).subs(X, -X)
    printed_c = sp.simplify(-sp.limit(fp / fm, X, sp.oo))
    fixed_c = sp.simplify(-sp.limit(fm / fp, X, sp.oo))
    odd_c = sp.simplify(-sp.limit(_law("cubic").f / _law("cubic").f.subs(X, -X), X, sp.oo))
    printed_ok = printed_c == 0
    return Outcome(printed_ok, f"for the buckling law the printed ratio gives c = {printed_c}, not 0; the inverted "
                   f"ratio f(-x)/f(x) gives c = {fixed_c} (and c = {odd_c} for an odd law), which is what Eq. 26, "
                   "q = (1+c)/2 and 'q = 1/2 for buckling' need",
                   fixed_c == 0 and odd_c == 1, r"\lim_{x\to x_\infty} f(-x)/f(x) = -c")


@claim("si.eq26", "SI §4.3.2 Eq. 26", r"\tilde f(x) \sim q f(x),\ q = (1+c)/2")
def _eq26() -> Outcome:
    res = {}
    for name in _STRONG:
        law, st = _law(name), _strong(name)
        fp = law.branch(+1)
        odd = (fp - law.branch(-1).subs(X, -X)) / 2
        res[name] = (sp.simplify(sp.limit(odd / fp, X, st.x_inf, "-")), st.q)
    ok = all(sp.simplify(a - b) == 0 for a, b in res.values())
    return Outcome(ok, "lim f~/f = q with c from the corrected Eq. 25: " +
                   ", ".join(f"{n} {a}" for n, (a, _) in res.items()))


def _S_checks(name: str):
    law = _law(name)
    with mpmath.workdps(_DPS):
        out = []
        for k in _large_ks(law):
            S, _ = _S(law, k)
            St, _ = _S(law, k, odd=True)
            out.append((k, S, St))
    return out


@claim("si.eq27", "SI §4.3.2 Eq. 27", r"\sigma = S(k_{lin}),\ S(k) = f(f'^{-1}(k))")
def _eq27() -> Outcome:
    worst = 0
    with mpmath.workdps(_DPS):
        for name, _, p in _chain_points():
            worst = max(worst, _rel(_S(_law(name), p.k_lin)[0], p.sigma))
    return Outcome(worst < 1e-20, f"S(k_lin) returns sigma to {_fmt(worst, 2)} on 3 laws x 3 stresses")


@claim("si.eq28", "SI §4.3.2 Eq. 28", r"F = \tilde S(k_{nl}),\ \tilde S(k) = \tilde f(\tilde f'^{-1}(k))")
def _eq28() -> Outcome:
    worst = 0
    with mpmath.workdps(_DPS):
        for name in ("exponential", "wlc", "powerlaw_buckling"):
            law = _law(name)
            for x in ("0.01", "0.1", "0.5"):
                xx = mpmath.mpf(x)
                worst = max(worst, _rel(_S(law, law.mp.dodd(xx), odd=True)[0], law.mp.odd(xx)))
    return Outcome(worst < 1e-20, f"S~(k_nl(x)) returns F_ref(x) to {_fmt(worst, 2)}")


@claim("si.eq29", "SI §4.3.2 Eq. 29", r"F_{eff}(\sigma) = \tilde S(S^{-1}(\sigma))  (text: 'rewrite Eq. 23')")
def _eq29() -> Outcome:
    worst = 0
    with mpmath.workdps(_DPS):
        for name, _, p in _chain_points():
            worst = max(worst, _rel(_S(_law(name), p.k_lin, odd=True)[0], p.feff))
    return Outcome(worst < 1e-20, f"S~(S^-1(sigma)) equals F_eff to {_fmt(worst, 2)}; it rewrites Eq. 15 "
                   "(the text's 'Eq. 23' is a wrong reference)")


def _ratio_limits(name: str):
    """(S/S~ at the largest k, F_eff/sigma at the largest sigma)."""
    k, S, St = _S_checks(name)[-1]
    with mpmath.workdps(_DPS):
        p = feff_exact(_law(name), S, 25)
    return S / St, p.ratio


@claim("si.eq30", "SI §4.3.2 Eq. 30", r"S(k)/\tilde S(k) \to b,\ 0 < b < \infty  (with F_{eff} = b\sigma)")
def _eq30() -> Outcome:
    rows = {n: _ratio_limits(n) for n in ("powerlaw_buckling", "wlc")}
    printed_ok = all(_rel(r, b) < 1e-3 for r, b in rows.values())
    corrected_ok = all(_rel(1 / r, b) < 1e-3 for r, b in rows.values())
    return Outcome(printed_ok, "at k = 1e12 k0: " + "; ".join(
        f"{n}: S/S~ = {_fmt(r)}, F_eff/sigma = {_fmt(b)}" for n, (r, b) in rows.items()) +
        ": S/S~ tends to 1/b, not b", corrected_ok, r"\tilde S(k)/S(k) \to b")


@claim("si.eq31", "SI §4.3.2 Eq. 31", r"\tilde f'^{-1}(k) \sim f'^{-1}(k/q)")
def _eq31() -> Outcome:
    rows = {}
    with mpmath.workdps(_DPS):
        for name in _STRONG:
            law, q = _law(name), _mp(_strong(name).q)
            k = _large_ks(law, (14,))[0]
            rows[name] = _S(law, k, odd=True)[1] / _S(law, k / q)[1]
    ok = all(abs(r - 1) < 0.05 for r in rows.values())
    return Outcome(ok, "ratio at k = 1e14 k0: " + ", ".join(f"{n} {_fmt(r, 5)}" for n, r in rows.items()))


@claim("si.eq32", "SI §4.3.2 Eq. 32", r"\tilde S(k) \sim q S(k/q)")
def _eq32() -> Outcome:
    rows = {}
    with mpmath.workdps(_DPS):
        for name in _STRONG:
            law, q = _law(name), _mp(_strong(name).q)
            k = _large_ks(law, (12,))[0]
            rows[name] = _S(law, k, odd=True)[0] / (q * _S(law, k / q)[0])
    ok = all(abs(r - 1) < 1e-3 for r in rows.values())
    return Outcome(ok, "S~(k) / (q S(k/q)) at k = 1e12 k0: " + ", ".join(f"{n} {_fmt(r, 6)}" for n, r in rows.items()))


@claim("si.eq33", "SI §4.3.2 Eq. 33", r"S(k) \sim b q S(k/q)")
def _eq33() -> Outcome:
    rows = {}
    with mpmath.workdps(_DPS):
        for name in ("powerlaw_buckling", "wlc"):
            law, q = _law(name), _mp(_strong(name).q)
            k = _large_ks(law, (12,))[0]
            b = _ratio_limits(name)[1]
            S, Sq = _S(law, k)[0], _S(law, k / q)[0]
            rows[name] = (S / (b * q * Sq), S / (q / b * Sq))
    printed_ok = all(abs(p - 1) < 1e-3 for p, _ in rows.values())
    corrected_ok = all(abs(c - 1) < 1e-3 for _, c in rows.values())
    return Outcome(printed_ok, "S(k) / [b q S(k/q)] at k = 1e12 k0: " + ", ".join(
        f"{n} {_fmt(p)}" for n, (p, _) in rows.items()) + "; S(k) / [(q/b) S(k/q)]: " + ", ".join(
        f"{n} {_fmt(c)}" for n, (_, c) in rows.items()), corrected_ok, r"S(k) \sim (q/b)\, S(k/q)")


@claim("si.eq34", "SI §4.3.2 Eq. 34", r"S(k) \sim A k^\alpha")
def _eq34() -> Outcome:
    rows = {}
    with mpmath.workdps(_DPS):
        for name in _STRONG:
            law = _law(name)
            k1, k2 = _large_ks(law, (10, 12))
            slope = mpmath.log(_S(law, k2)[0] / _S(law, k1)[0]) / mpmath.log(k2 / k1)
            rows[name] = (float(slope), float(_strong(name).alpha))
    ok = all(abs(s - a) < 1e-2 for s, a in rows.values())
    return Outcome(ok, "log-slope of S between 1e10 k0 and 1e12 k0 vs alpha = lim f'^2/(f f''): " +
                   ", ".join(f"{n} {s:.4f}/{a:.4f}" for n, (s, a) in rows.items()),
                   details={"alpha": {n: a for n, (_, a) in rows.items()}})


@claim("si.eq35", "SI §4.3.2 Eq. 35", r"\alpha = 1 + \log b / \log q")
def _eq35() -> Outcome:
    rows = {}
    for name in ("powerlaw_buckling", "wlc"):
        b = float(_ratio_limits(name)[1])
        q, alpha = float(_strong(name).q), float(_strong(name).alpha)
        rows[name] = (1 + math.log(b) / math.log(q), 1 - math.log(b) / math.log(q), alpha)
    printed_ok = all(abs(p - a) < 1e-3 for p, _, a in rows.values())
    corrected_ok = all(abs(c - a) < 1e-3 for _, c, a in rows.values())
    return Outcome(printed_ok, "with b = F_eff/sigma measured at large stress: " + "; ".join(
        f"{n}: printed {p:.4f}, 1 - log b/log q = {c:.4f}, alpha = {a:.4f}" for n, (p, c, a) in rows.items()),
        corrected_ok, r"\alpha = 1 - \log b/\log q \iff b = q^{1-\alpha}")


@claim("si.eq36", "SI §4.3.3 Eq. 36", r"f'^{-1}(k) \sim f^{-1}(A k^\alpha)")
def _eq36() -> Outcome:
    rows = {}
    with mpmath.workdps(_DPS):
        for name in ("exponential", "powerlaw_buckling", "quintic"):
            law = _law(name)
            alpha = _mp(_strong(name).alpha)
            k1, k2 = _large_ks(law, (11, 12))
            S2, x2 = _S(law, k2)
            A = S2 / k2**alpha
            k = k1
            x = _S(law, k)[1]
            inv = invert_increasing(law.mp.f, law.mp.df, A * k**alpha, 0, mpmath.inf, what="f^-1")
            rows[name] = x / inv
    ok = all(abs(r - 1) < 1e-2 for r in rows.values())
    return Outcome(ok, "f'^-1(k) / f^-1(A k^alpha) at k = 1e11 k0 (A fitted at 1e12 k0): " +
                   ", ".join(f"{n} {_fmt(r, 6)}" for n, r in rows.items()))


@claim("si.eq37", "SI §4.3.3 Eq. 37", r"f'(x) \sim [f(x)/A]^{1/\alpha}")
def _eq37() -> Outcome:
    rows = {}
    with mpmath.workdps(_DPS):
        for name in _STRONG:
            law = _law(name)
            alpha = _mp(_strong(name).alpha)
            k1, k2 = _large_ks(law, (10, 12))
            S1, x1 = _S(law, k1)
            S2, _ = _S(law, k2)
            A = S2 / k2**alpha
            rows[name] = law.mp.df(x1) / (S1 / A) ** (1 / alpha)
    ok = all(abs(r - 1) < 1e-2 for r in rows.values())
    return Outcome(ok, "f'(x) / (f/A)^(1/alpha) at k = 1e10 k0: " + ", ".join(f"{n} {_fmt(r, 5)}" for n, r in rows.items()))


def _alpha_of(expr: sp.Expr, x_inf) -> sp.Expr:
    return sp.simplify(sp.limit(sp.diff(expr, X) ** 2 / (expr * sp.diff(expr, X, 2)), X, x_inf, "-"))


@claim("si.eq38", "SI §4.3.3 Eq. 38",
       r"f \sim x^{\alpha/(1-\alpha)} (0<\alpha<1);\ \exp(\mu x) (\alpha=1);\ (x_\infty-x)^{-\alpha/(\alpha-1)} (\alpha>1)")
def _eq38() -> Outcome:
    one = sp.Integer(1)
    printed, fixed = {}, {}
    for alpha in (sp.Rational(2, 3), sp.Rational(3, 4)):
        printed[str(alpha)] = _alpha_of(X ** (alpha / (1 - alpha)), sp.oo)
        fixed[str(alpha)] = _alpha_of((one - X) ** (-alpha / (1 - alpha)), one)
    for alpha in (sp.Rational(3, 2), sp.Integer(2)):
        printed[str(alpha)] = _alpha_of((one - X) ** (-alpha / (alpha - 1)), one)
        fixed[str(alpha)] = _alpha_of(X ** (alpha / (alpha - 1)), sp.oo)
    exp_alpha = _alpha_of(sp.exp(3 * X), sp.oo)
    printed_ok = all(sp.simplify(v - sp.Rational(a)) == 0 for a, v in printed.items()) and exp_alpha == 1
    corrected_ok = all(sp.simplify(v - sp.Rational(a)) == 0 for a, v in fixed.items()) and exp_alpha == 1
    return Outcome(printed_ok, "alpha of each printed form (should equal the alpha it is listed for): " +
                   ", ".join(f"{a} -> {v}" for a, v in printed.items()) + "; swapping the two power-law cases: " +
                   ", ".join(f"{a} -> {v}" for a, v in fixed.items()),
                   corrected_ok, r"f \sim (x_\infty - x)^{-\alpha/(1-\alpha)} (0<\alpha<1);\ \exp(\mu x) (\alpha=1);"
                   r"\ x^{\alpha/(\alpha-1)} (\alpha>1)", {"printed": {a: str(v) for a, v in printed.items()},
                                                          "corrected": {a: str(v) for a, v in fixed.items()}})


@claim("si.4.3.2.q_buckling", "SI §4.3.2", "q = 1/2 for a buckling material")
def _q_buckling() -> Outcome:
    qs = {n: _strong(n).q for n in ("powerlaw_buckling", "wlc", "exponential")}
    return Outcome(all(q == sp.Rational(1, 2) for q in qs.values()),
                   "q = " + ", ".join(f"{q} ({n})" for n, q in qs.items()) + " for laws whose compression force stays bounded")


@claim("si.4.3.2.q_one", "SI §4.3.2", "if q = 1 (asymptotically odd), Eq. 33 only implies b = 1")
def _q_one() -> Outcome:
    rows = {}
    for name in ("polynomial", "quintic", "cubic"):
        st = _strong(name)
        with mpmath.workdps(_DPS):
            rows[name] = (st.q, float(feff_exact(_law(name), "1e8", 20).ratio))
    ok = all(q == 1 and abs(r - 1) < 1e-3 for q, r in rows.values())
    return Outcome(ok, "F_eff/sigma at sigma = 1e8: " + ", ".join(f"{n} (q={q}) {r:.6f}" for n, (q, r) in rows.items()))


@claim("si.4.3.3.exponential", "SI §4.3.3", "exponential stiffening has alpha = 1")
def _alpha_exp() -> Outcome:
    a = _strong("exponential").alpha
    return Outcome(a == 1, f"alpha = lim f'^2/(f f'') = {a} for exp(50x) - 1")


@claim("si.4.3.3.wlc", "SI §4.3.3", "the worm-like chain model has alpha = 2")
def _alpha_wlc() -> Outcome:
    a = _strong("wlc").alpha
    with mpmath.workdps(_DPS):
        law = _law("wlc")
        k1, k2 = _large_ks(law, (10, 12))
        slope = mpmath.log(_S(law, k2)[0] / _S(law, k1)[0]) / mpmath.log(k2 / k1)
    return Outcome(a == 2, f"alpha = {a} symbolically (f ~ (1-x)^-2/4, f' ~ (1-x)^-3/2, so S ~ k^(2/3)); "
                   f"numeric log-slope of S {float(slope):.5f}", a == sp.Rational(2, 3) and abs(float(slope) - 2 / 3) < 1e-3,
                   r"\alpha_{WLC} = 2/3")


@claim("si.4.3.3.iff", "SI §4.3.3",
       "F_eff becomes exactly proportional to sigma in the strong regime iff S is asymptotically a power law")
def _iff() -> Outcome:
    # 'if': every catalog law with power-law S has F_eff/sigma -> q^(1-alpha)
    rows = {}
    for name in ("exponential", "wlc", "powerlaw_buckling", "quintic"):
        st = _strong(name)
        with mpmath.workdps(_DPS):
            r = feff_exact(_law(name), "1e9", 20).ratio
        rows[name] = (float(r), float(st.b))
    if_ok = all(abs(r - b) < 5e-3 for r, b in rows.values())
    # 'only if' fails: S = k^alpha (1 + eps cos(2 pi log k / log q)) also satisfies S(k) = (q/b) S(k/q)
    alpha, eps, q = sp.Symbol("alpha", positive=True), sp.Rational(1, 10), sp.Rational(1, 2)
    S = _k ** alpha * (1 + eps * sp.cos(2 * sp.pi * sp.log(_k) / sp.log(q)))
    b = q ** (1 - alpha)
    residual = sp.simplify(sp.expand_log(S - q / b * S.subs(_k, _k / q), force=True))
    log_periodic_solves = residual == 0
    return Outcome(if_ok and not log_periodic_solves,
                   "'if': F_eff/sigma -> q^(1-alpha) at sigma=1e9: " + ", ".join(
                       f"{n} {r:.4f}/{b:.4f}" for n, (r, b) in rows.items()) +
                   f"; 'only if': the log-periodic S = k^alpha(1 + cos(2 pi log k/log q)/10) solves Eq. 33 too "
                   f"(residual {residual}), as the footnote concedes",
                   if_ok and log_periodic_solves,
                   r"F_{eff}/\sigma \to b \iff S(k) \sim k^\alpha \phi(\log k),\ \phi\ \log q\text{-periodic};"
                   r"\ b = q^{1-\alpha}")


# ============================================================================ main text / SI §2
@claim("si.2.eq1", "SI §2 Eq. 1",
       "f(x) = exp(mu x) - 1 gives k_nl = df/dx proportional to f at large forces")
def _si2_eq1() -> Outcome:
    law = _law("exponential")
    ok = _zero(law.df - 50 * (law.f + 1))
    with mpmath.workdps(_DPS):
        x = mpmath.mpf("0.5")
        ratio = law.mp.dodd(x) / (50 * law.mp.odd(x))
    return Outcome(ok and abs(ratio - 1) < 1e-10, f"f' = mu (f + 1) exactly; for the probe, k_nl/(mu F) = "
                   f"{_fmt(ratio, 12)} at x = 0.5 (k_nl = mu sqrt(1 + F^2))")


@claim("main.eq1", "main text Eq. 1", r"\sigma_{loc} \approx a F_{eff}\ \text{for } k_{lin} \gg k_0")
def _main_eq1() -> Outcome:
    rows = {}
    for name in ("exponential", "wlc", "powerlaw_buckling"):
        law, st = _law(name), _strong(name)
        with mpmath.workdps(_DPS):
            weak = float(feff_exact(law, 1e-6 * law.k0, 20).ratio)
            strong = float(feff_exact(law, 1e9 * law.k0, 20).ratio)
        rows[name] = (1 / float(st.b), 1 / strong, 1 / weak)
    ok = all(abs(a - s) / a < 5e-3 for a, s, _ in rows.values())
    return Outcome(ok, "a = 1/b = q^(alpha-1) vs sigma/F_eff at sigma = 1e9 k0 (and at 1e-6 k0): " + "; ".join(
        f"{n} {a:.4f} vs {s:.4f} ({w:.2g})" for n, (a, s, w) in rows.items()) +
        " -- proportional only in the strong regime, as stated",
        details={n: {"a_predicted": a, "a_strong": s, "a_weak": w} for n, (a, s, w) in rows.items()})
