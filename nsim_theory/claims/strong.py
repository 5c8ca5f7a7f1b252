"""SI §4.3.2, the strongly nonlinear regime: Eqs. 24-35, q = 1/2 for buckling, q = 1."""

from __future__ import annotations

import math
from functools import lru_cache

import mpmath
import sympy as sp

from ..exact import feff_exact
from ..laws import Law, X
from ..symbolic import K, strong_regime
from ._core import Outcome, claim, numeric, symbolic
from ._tools import DPS, STRONG, S, chain, chain_points, fmt, large_ks, law, mp, rel, strong

_TWO = ("powerlaw_buckling", "wlc")          # b != 1: the laws that tell b from 1/b


def _near_end(lw: Law, decade: int) -> mpmath.mpf:
    """A point 10^-decade from a finite end of the domain, or 10^decade on an infinite one."""
    hi = lw.domain[1]
    return mpmath.mpf(10) ** decade if math.isinf(hi) else mpmath.mpf(hi) - mpmath.mpf(10) ** (-decade)


@claim("si.eq24", "SI §4.3.2 Eq. 24", r"\lim_{x \to x_\infty} f'(x) = \infty  (excludes linear and softening laws)")
def _eq24() -> Outcome:
    diverging = {n: strong(n).stiffness_diverges for n in STRONG}
    soft_law = Law("x/(1 + x)", domain=(-0.9, math.inf))
    soft = strong_regime(soft_law).stiffness_diverges
    lin = strong_regime(law("linear")).stiffness_diverges
    growth = {}
    with mpmath.workdps(DPS):
        for n in STRONG:
            lw = law(n)
            ks = [mpmath.diff(lw.mp.f, _near_end(lw, d)) for d in (2, 4, 6)]
            growth[n] = float(ks[-1] / lw.k0)
        soft_k = float(mpmath.diff(soft_law.mp.f, mpmath.mpf(10) ** 6))
    num_ok = all(g > 1e6 for g in growth.values()) and soft_k < 1e-6
    return Outcome("f' diverges for every strongly nonlinear catalog law; not for the linear law nor the softening "
                   "x/(1+x), as stated", (
                       symbolic("sympy limit of f' at the end of the domain", {**diverging, "x/(1+x)": soft,
                                                                             "linear": lin},
                                all(diverging.values()) and not soft and not lin),
                       numeric("f'/k0 by mpmath.diff 1e-6 from a finite end (or at 1e6), and for x/(1+x) at 1e6",
                               {**{n: f"{g:.3g}" for n, g in growth.items()}, "x/(1+x)": f"{soft_k:.3g}"}, num_ok)),
                   details={"diverges": diverging})


def _c_limits(name: str):
    lw = law(name)
    fp, fm = lw.branch(+1), lw.branch(-1).subs(X, -X)
    return sp.simplify(-sp.limit(fp / fm, X, sp.oo)), sp.simplify(-sp.limit(fm / fp, X, sp.oo))


@claim("si.eq25", "SI §4.3.2 Eq. 25", r"\lim_{x\to x_\infty} f(x)/f(-x) = -c,\ c = 0 \text{ for a buckling material}")
def _eq25() -> Outcome:
    printed_c, fixed_c = _c_limits("powerlaw_buckling")
    _, odd_c = _c_limits("cubic")
    lw = law("powerlaw_buckling")
    with mpmath.workdps(DPS):
        x = mpmath.mpf(10) ** 8
        printed_n, fixed_n = -lw.mp.f(x) / lw.mp.f(-x), -lw.mp.f(-x) / lw.mp.f(x)
    return Outcome("for the buckling law the printed ratio f(x)/f(-x) diverges; the inverted ratio f(-x)/f(x) "
                   "gives c = 0 (and c = 1 for an odd law), which is what Eq. 26, q = (1+c)/2 and 'q = 1/2 for "
                   "buckling' need", (
                       symbolic("sympy limit of -f(x)/f(-x), buckling law", printed_c, printed_c == 0),
                       numeric("-f(x)/f(-x) at x = 1e8, buckling law", fmt(printed_n, 4), abs(printed_n) < 1e-3),
                       symbolic("sympy limit of -f(-x)/f(x): buckling, cubic", f"{fixed_c}, {odd_c}",
                                fixed_c == 0 and odd_c == 1, "corrected"),
                       numeric("-f(-x)/f(x) at x = 1e8, buckling law", fmt(fixed_n, 4), abs(fixed_n) < 1e-6,
                               "corrected")),
                   r"\lim_{x\to x_\infty} f(-x)/f(x) = -c")


@claim("si.eq26", "SI §4.3.2 Eq. 26", r"\tilde f(x) \sim q f(x),\ q = (1+c)/2")
def _eq26() -> Outcome:
    res, near = {}, {}
    with mpmath.workdps(DPS):
        for name in STRONG:
            lw, st = law(name), strong(name)
            fp = lw.branch(+1)
            odd = (fp - lw.branch(-1).subs(X, -X)) / 2
            res[name] = sp.simplify(sp.limit(odd / fp, X, st.x_inf, "-") - st.q)
            x = _near_end(lw, 8)
            near[name] = float(abs(lw.mp.odd(x) / lw.mp.f(x) - mp(st.q)))
    return Outcome("f~/f tends to q = (1+c)/2 with c from the corrected Eq. 25", (
        symbolic("sympy limit of f~/f minus q", res, all(r == 0 for r in res.values())),
        numeric("|f~/f - q| evaluated 1e-8 from a finite end of the domain (or at x = 1e8)",
                {n: f"{v:.1e}" for n, v in near.items()}, all(v < 1e-3 for v in near.values()))))


@lru_cache(maxsize=None)
def _points():
    return chain_points()


def _exp_S():
    """S and S~ of exp(50x) - 1 in closed form; a TimeoutError (the claim is then undecided,
    with the reason) where sympy did not find them within the strong-regime limit."""
    st = strong("exponential")
    if st.S is None or st.S_odd is None:
        raise TimeoutError("S(k) or S~(k) of exp(50x) - 1 was not found in closed form: " + "; ".join(st.notes))
    return st.S, st.S_odd


@claim("si.eq27", "SI §4.3.2 Eq. 27", r"\sigma = S(k_{lin}),\ S(k) = f(f'^{-1}(k))")
def _eq27() -> Outcome:
    S_exp, _ = _exp_S()
    lw = law("exponential")
    res = sp.simplify(S_exp.subs(K, sp.diff(lw.f, X)) - lw.f)
    with mpmath.workdps(DPS):
        worst = max(rel(S(law(n), lib.k_lin)[0], lib.sigma) for n, _, lib, _ in _points())
    return Outcome("S composes f with the inverse of f'", (
        symbolic("sympy: S(f'(x)) - f(x) for the closed-form S of exp(50x)-1", res, res == 0),
        numeric("S(k_lin) by the independent route (mpmath.findroot of mpmath.diff f = k) at the k_lin of "
                "nsim_theory.exact, 3 laws x 3 stresses", fmt(worst, 2), worst < 1e-20)))


@claim("si.eq28", "SI §4.3.2 Eq. 28", r"F = \tilde S(k_{nl}),\ \tilde S(k) = \tilde f(\tilde f'^{-1}(k))")
def _eq28() -> Outcome:
    _, So = _exp_S()
    lw = law("exponential")
    v = sp.Symbol("v", positive=True)        # x > 0 as exp(50x) = 1 + v
    res = (So.subs(K, sp.diff(lw.odd, X)) - lw.odd).subs(X, sp.log(1 + v) / 50)
    res = sp.simplify(res.replace(lambda e: e.is_Pow and e.exp == sp.S.Half,
                                  lambda e: sp.sqrt(sp.factor(e.base))))     # sqrt((v + 2)^2) = v + 2
    worst = 0
    with mpmath.workdps(DPS):
        for name in ("exponential", "wlc", "powerlaw_buckling"):
            lw2 = law(name)
            for x in ("0.01", "0.1", "0.5"):
                xx = mpmath.mpf(x)
                worst = max(worst, rel(S(lw2, lw2.mp.dodd(xx), odd=True)[0], lw2.mp.odd(xx)))
    return Outcome("S~ composes f~ with the inverse of f~'", (
        symbolic("sympy: S~(f~'(x)) - f~(x) for x > 0 (exp(50x) = 1 + v, v > 0), closed-form S~ of exp(50x)-1", res, res == 0),
        numeric("S~ by the independent route at k = Law.mp.dodd(x), x = 0.01, 0.1, 0.5, against f~(x)",
                fmt(worst, 2), worst < 1e-20)))


@claim("si.eq29", "SI §4.3.2 Eq. 29", r"F_{eff}(\sigma) = \tilde S(S^{-1}(\sigma))  (text: 'rewrite Eq. 23')")
def _eq29() -> Outcome:
    S_exp, So = _exp_S()
    sig = sp.Symbol("sigma", positive=True)
    k_of = [k for k in sp.solve(sp.Eq(S_exp, sig), K) if k.subs(sig, 1).is_positive]
    res = sp.simplify(So.subs(K, k_of[0]) - sp.sqrt(sig * (sig + 2))) if len(k_of) == 1 else None
    with mpmath.workdps(DPS):
        worst = max(rel(S(law(n), lib.k_lin, odd=True)[0], lib.feff) for n, _, lib, _ in _points())
    return Outcome("S~(S^-1(sigma)) rewrites Eq. 15 (the text's 'Eq. 23' is a wrong reference)", (
        symbolic("sympy: S~(S^-1(sigma)) - sqrt(sigma(sigma+2)) for exp(50x)-1", res, res == 0),
        numeric("S~(k_lin) by the independent route against F_eff of nsim_theory.exact, 3 laws x 3 stresses",
                fmt(worst, 2), worst < 1e-20)))


@lru_cache(maxsize=None)
def _ratio_limits(name: str):
    """(S/S~ at k = 1e12 k0, F_eff/sigma at sigma = S(1e12 k0)), independent route for both."""
    lw = law(name)
    with mpmath.workdps(DPS):
        k = large_ks(lw, (12,))[0]
        s, so = S(lw, k)[0], S(lw, k, odd=True)[0]
        c = chain(lw, s)
        return s / so, c.feff / c.sigma


def _power_law_identity(printed):
    """Simplify ``printed(q, alpha, b)`` for S = A k^alpha, b = q^(1-alpha): zero means it holds."""
    q, alpha, A = sp.symbols("q alpha A", positive=True)
    return sp.simplify(sp.powsimp(sp.expand_power_base(printed(q, alpha, A, q ** (1 - alpha)), force=True),
                                  force=True))


@claim("si.eq30", "SI §4.3.2 Eq. 30", r"S(k)/\tilde S(k) \to b,\ 0 < b < \infty  (with F_{eff} = b\sigma)")
def _eq30() -> Outcome:
    rows = {n: _ratio_limits(n) for n in _TWO}
    # with S~(k) ~ q S(k/q) (Eq. 32) and S = A k^alpha: S/S~ -> q^(alpha-1) = 1/b
    printed = _power_law_identity(lambda q, al, A, b: A * K**al / (q * A * (K / q) ** al) - b)
    fixed = _power_law_identity(lambda q, al, A, b: q * A * (K / q) ** al / (A * K**al) - b)
    return Outcome("S/S~ tends to 1/b, not b (they agree only where b = 1)", (
        symbolic("sympy: S/S~ - b for S = A k^alpha, S~ = q S(k/q) (Eq. 32), b = q^(1-alpha)", printed, printed == 0),
        numeric("S/S~ at k = 1e12 k0 against F_eff/sigma at sigma = S(k), both by the independent route",
                {n: f"{fmt(r)} vs {fmt(b)}" for n, (r, b) in rows.items()},
                all(rel(r, b) < 1e-3 for r, b in rows.values())),
        symbolic("sympy: S~/S - b, same assumptions", fixed, fixed == 0, "corrected"),
        numeric("S~/S at k = 1e12 k0 against F_eff/sigma", {n: f"{fmt(1 / r)} vs {fmt(b)}" for n, (r, b) in rows.items()},
                all(rel(1 / r, b) < 1e-3 for r, b in rows.values()), "corrected")),
                   r"\tilde S(k)/S(k) \to b")


@claim("si.eq31", "SI §4.3.2 Eq. 31", r"\tilde f'^{-1}(k) \sim f'^{-1}(k/q)")
def _eq31() -> Outcome:
    lim = {}
    rows = {}
    with mpmath.workdps(DPS):
        for name in STRONG:
            lw, st = law(name), strong(name)
            fp = lw.branch(+1)
            odd = (fp - lw.branch(-1).subs(X, -X)) / 2
            lim[name] = sp.simplify(sp.limit(sp.diff(odd, X) / sp.diff(fp, X), X, st.x_inf, "-") - st.q)
            k = large_ks(lw, (14,))[0]
            rows[name] = S(lw, k, odd=True)[1] / S(lw, k / mp(st.q))[1]
    return Outcome("f~' ~ q f' at the end of the domain, so their inverses are related by k -> k/q", (
        symbolic("sympy limit of f~'/f' minus q", lim, all(v == 0 for v in lim.values())),
        numeric("f~'^-1(k) / f'^-1(k/q) at k = 1e14 k0, independent route", {n: fmt(r, 5) for n, r in rows.items()},
                all(abs(r - 1) < 0.05 for r in rows.values()))))


@claim("si.eq32", "SI §4.3.2 Eq. 32", r"\tilde S(k) \sim q S(k/q)")
def _eq32() -> Outcome:
    S_exp, So = _exp_S()
    q = strong("exponential").q
    lim = sp.limit(So / (q * S_exp.subs(K, K / q)), K, sp.oo)
    rows = {}
    with mpmath.workdps(DPS):
        for name in STRONG:
            lw, qq = law(name), mp(strong(name).q)
            k = large_ks(lw, (12,))[0]
            rows[name] = S(lw, k, odd=True)[0] / (qq * S(lw, k / qq)[0])
    return Outcome("S~(k) / (q S(k/q)) tends to 1", (
        symbolic("sympy limit of S~(k) / (q S(k/q)) for the closed forms of exp(50x)-1", lim, lim == 1),
        numeric("S~(k) / (q S(k/q)) at k = 1e12 k0, independent route", {n: fmt(r, 6) for n, r in rows.items()},
                all(abs(r - 1) < 1e-3 for r in rows.values()))))


@claim("si.eq33", "SI §4.3.2 Eq. 33", r"S(k) \sim b q S(k/q)")
def _eq33() -> Outcome:
    printed = _power_law_identity(lambda q, al, A, b: A * K**al - b * q * A * (K / q) ** al)
    fixed = _power_law_identity(lambda q, al, A, b: A * K**al - q / b * A * (K / q) ** al)
    rows = {}
    with mpmath.workdps(DPS):
        for name in _TWO:
            lw, q = law(name), mp(strong(name).q)
            k = large_ks(lw, (12,))[0]
            b = _ratio_limits(name)[1]
            s, sq = S(lw, k)[0], S(lw, k / q)[0]
            rows[name] = (s / (b * q * sq), s / (q / b * sq))
    return Outcome("combining Eq. 32 with S~ ~ b S gives S(k) ~ (q/b) S(k/q)", (
        symbolic("sympy: A k^alpha - b q A (k/q)^alpha with b = q^(1-alpha)", printed, printed == 0),
        numeric("S(k) / [b q S(k/q)] at k = 1e12 k0 (b = F_eff/sigma measured there)",
                {n: fmt(p) for n, (p, _) in rows.items()}, all(abs(p - 1) < 1e-3 for p, _ in rows.values())),
        symbolic("sympy: A k^alpha - (q/b) A (k/q)^alpha", fixed, fixed == 0, "corrected"),
        numeric("S(k) / [(q/b) S(k/q)] at k = 1e12 k0", {n: fmt(c) for n, (_, c) in rows.items()},
                all(abs(c - 1) < 1e-3 for _, c in rows.values()), "corrected")),
                   r"S(k) \sim (q/b)\, S(k/q)")


def log_slope(lw: Law, d1: int = 10, d2: int = 12) -> float:
    """d log S / d log k between 10^d1 k0 and 10^d2 k0 (independent route)."""
    with mpmath.workdps(DPS):
        k1, k2 = large_ks(lw, (d1, d2))
        return float(mpmath.log(S(lw, k2)[0] / S(lw, k1)[0]) / mpmath.log(k2 / k1))


@claim("si.eq34", "SI §4.3.2 Eq. 34", r"S(k) \sim A k^\alpha")
def _eq34() -> Outcome:
    rows = {n: (log_slope(law(n)), float(strong(n).alpha)) for n in STRONG}
    S_exp, _ = _exp_S()
    slope = sp.limit(sp.diff(sp.log(S_exp), K) * K, K, sp.oo)
    return Outcome("S is asymptotically a power law for the catalog laws, with alpha = lim f'^2/(f f'')", (
        symbolic("sympy limit of dlog S/dlog k for the closed-form S of exp(50x)-1, against alpha", slope,
                 slope == strong("exponential").alpha),
        numeric("log-slope of S between 1e10 k0 and 1e12 k0 (independent route) vs alpha", {
            n: f"{s:.4f}/{a:.4f}" for n, (s, a) in rows.items()}, all(abs(s - a) < 1e-2 for s, a in rows.values()))),
                   details={"alpha": {n: a for n, (_, a) in rows.items()}})


@claim("si.eq35", "SI §4.3.2 Eq. 35", r"\alpha = 1 + \log b / \log q")
def _eq35() -> Outcome:
    q, alpha, b = sp.symbols("q alpha b", positive=True)
    solved = sp.solve(sp.Eq(b, q ** (1 - alpha)), alpha)
    printed_res = sp.simplify(solved[0] - (1 + sp.log(b) / sp.log(q))) if len(solved) == 1 else None
    fixed_res = sp.simplify(solved[0] - (1 - sp.log(b) / sp.log(q))) if len(solved) == 1 else None
    rows = {}
    for name in _TWO:
        bb = float(_ratio_limits(name)[1])
        qq, aa = float(strong(name).q), float(strong(name).alpha)
        rows[name] = (1 + math.log(bb) / math.log(qq), 1 - math.log(bb) / math.log(qq), aa)
    return Outcome("b = q^(1-alpha) (Eq. 33 with S = A k^alpha) solved for alpha", (
        symbolic("sympy.solve of b = q^(1-alpha) for alpha, minus the printed form", printed_res, printed_res == 0),
        numeric("printed alpha from b = F_eff/sigma at k = 1e12 k0, against alpha = lim f'^2/(f f'')",
                {n: f"{p:.4f} vs {a:.4f}" for n, (p, _, a) in rows.items()},
                all(abs(p - a) < 1e-3 for p, _, a in rows.values())),
        symbolic("sympy: the same, minus 1 - log b/log q", fixed_res, fixed_res == 0, "corrected"),
        numeric("1 - log b/log q against alpha", {n: f"{c:.4f} vs {a:.4f}" for n, (_, c, a) in rows.items()},
                all(abs(c - a) < 1e-3 for _, c, a in rows.values()), "corrected")),
                   r"\alpha = 1 - \log b/\log q \iff b = q^{1-\alpha}")


@claim("si.4.3.2.q_buckling", "SI §4.3.2", "q = 1/2 for a buckling material")
def _q_buckling() -> Outcome:
    names = ("powerlaw_buckling", "wlc", "exponential")
    qs = {n: strong(n).q for n in names}
    near = {}
    with mpmath.workdps(DPS):
        for n in names:
            lw = law(n)
            x = _near_end(lw, 8)
            near[n] = float(lw.mp.odd(x) / lw.mp.f(x))
    return Outcome("laws whose compression force stays bounded have q = 1/2", (
        symbolic("sympy: q = (1 + c)/2 from the limit of f(-x)/f(x)", qs, all(q == sp.Rational(1, 2) for q in qs.values())),
        numeric("f~/f evaluated 1e-8 from the end of the domain (or at 1e8)", {n: f"{v:.6f}" for n, v in near.items()},
                all(abs(v - 0.5) < 1e-3 for v in near.values()))))


@claim("si.4.3.2.q_one", "SI §4.3.2", "if q = 1 (asymptotically odd), Eq. 33 only implies b = 1")
def _q_one() -> Outcome:
    names = ("polynomial", "quintic", "cubic")
    qs = {n: strong(n).q for n in names}
    rows = {}
    with mpmath.workdps(DPS):
        for n in names:
            rows[n] = (float(feff_exact(law(n), "1e8", 20).ratio), float(chain(law(n), "1e8").feff / mpmath.mpf("1e8")))
    b_of_q = sp.simplify(sp.Integer(1) ** (1 - sp.Symbol("alpha", positive=True)))
    return Outcome("q = 1 makes b = q^(1-alpha) = 1 whatever alpha", (
        symbolic("sympy: q of each law and q^(1-alpha) at q = 1", f"{qs}; {b_of_q}",
                 all(q == 1 for q in qs.values()) and b_of_q == 1),
        numeric("F_eff/sigma at sigma = 1e8: nsim_theory.exact / independent route",
                {n: f"{a:.6f}/{b:.6f}" for n, (a, b) in rows.items()},
                all(abs(a - 1) < 1e-3 and abs(b - 1) < 1e-3 for a, b in rows.values()))))
