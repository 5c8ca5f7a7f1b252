"""The strong-regime 'iff' of SI §4.3.3, derived: which S make F_eff/sigma tend to a limit.

F_eff/sigma = S~(k)/S(k) at k = k_lin (Eqs. 27-29) and S~(k) ~ q S(k/q) (Eq. 32), so

    F_eff/sigma -> b  <=>  S(k)/S(k/q) -> q/b  (k -> oo; "~" means the ratio tends to 1).

For q < 1 write S(k) = k^alpha L(k) with alpha = 1 - log b/log q: the condition is
L(k/q)/L(k) -> 1 along the one ratio 1/q. That holds for every regularly varying S (k^alpha
times a slowly varying factor: log k, log log k, ...; Karamata) and for k^alpha phi(log k)
with phi periodic of period log(1/q) (the footnote's case), and for products of both; it fails
when L oscillates with another period or drifts (then F_eff/sigma has no limit). For q = 1
the condition is empty: b = 1 for every S. The printed form ('iff S is asymptotically a
power law') is wrong both ways of the footnote: slowly varying and log-periodic S converge too.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import mpmath
import sympy as sp

from ..errors import NsimError
from ..exact import feff_exact
from ._core import Outcome, numeric, symbolic
from ._tools import DPS, chain, k_, law, strong

_POWER = ("exponential", "wlc", "powerlaw_buckling", "quintic")
_SLOW = "log_stiffening"                     # catalog: x + x^2 + x^2 log(1 + x), S ~ k^2/(4 log k)
_EPS = mpmath.mpf("0.01")


def log_periodic_law(period: float):
    """f = (1+x)^3 (1 + eps sin(w log(1+x))) - 1 - (2 + eps w) x in tension, tanh(x) in compression.

    S(k) ~ k^(3/2) phi(log k) with phi of period ``period`` in log k (w = 4 pi / period);
    q = 1/2, so F_eff/sigma -> sqrt(2) iff the period divides log 2. Evaluated by the
    independent route (mpmath callables, no Law: sympy's integration of its energy is slow,
    and the claims need not pay for it).
    """
    w = 4 * mpmath.pi / mpmath.mpf(period)

    def f(x):
        if x < 0:
            return mpmath.tanh(x)
        return (1 + x) ** 3 * (1 + _EPS * mpmath.sin(w * mpmath.log1p(x))) - 1 - (2 + _EPS * w) * x

    odd = lambda x: (f(x) - f(-x)) / 2           # noqa: E731
    inf = math.inf
    return SimpleNamespace(mp=SimpleNamespace(f=f, odd=odd), domain=(-inf, inf), odd_domain=(-inf, inf),
                           mp_end=lambda which="hi": mpmath.ninf if which == "lo" else mpmath.inf,
                           name=f"log-periodic (period {period:.4g} in log k)")


def _ratio_exact(lw, s) -> tuple[mpmath.mpf, str]:
    """F_eff/sigma by nsim_theory.exact, or by the independent route where exact fails (and says so)."""
    try:
        return feff_exact(lw, s, 20).ratio, "exact"
    except (ArithmeticError, NsimError) as exc:
        with mpmath.workdps(DPS):
            c = chain(lw, s)
            return c.feff / c.sigma, f"independent (exact: {type(exc).__name__})"


def _ratios(lw, sigmas):
    with mpmath.workdps(DPS):
        return [chain(lw, s).feff / mpmath.mpf(s) for s in sigmas]


def iff_outcome() -> Outcome:
    q = sp.Rational(1, 2)
    # ---- symbolic: what Eq. 33 needs, on each kind of S
    slow = {"log k": sp.log(k_), "1/log k": 1 / sp.log(k_), "log log k": sp.log(sp.log(k_))}
    lims = {n: sp.limit(L.subs(k_, k_ / q) / L, k_, sp.oo) for n, L in slow.items()}
    phi = lambda period: 1 + sp.cos(2 * sp.pi * sp.log(k_) / period) / 10   # noqa: E731
    per_q = sp.simplify(sp.expand_log(phi(sp.log(1 / q)).subs(k_, k_ / q) - phi(sp.log(1 / q)), force=True))
    try:
        per_3 = sp.limit(phi(sp.log(3)).subs(k_, k_ / q) / phi(sp.log(3)), k_, sp.oo)
    except (NotImplementedError, ValueError):
        per_3 = sp.nan
    no_limit = not (per_3.is_number and per_3.is_finite and not isinstance(per_3, sp.AccumBounds))
    sym_ok = all(v == 1 for v in lims.values()) and per_q == 0 and no_limit
    # ---- numeric, far into the strong regime
    power, routes = {}, set()
    with mpmath.workdps(DPS):
        for n in _POWER:
            b = mpmath.mpf(str(sp.N(strong(n).b, 40)))
            vals = [_ratio_exact(law(n), s) for s in ("1e10", "1e30", "1e100")]
            power[n] = [abs(r / b - 1) for r, _ in vals]
            routes |= {f"{n} at 1e{e}: {how}" for (_, how), e in zip(vals, (10, 30, 100)) if how != "exact"}
    power_ok = all(v[-1] < 1e-6 and v[-1] <= v[0] for v in power.values())
    st_slow = strong(_SLOW)
    with mpmath.workdps(DPS):
        slow_lib = [feff_exact(law(_SLOW), s, 20).ratio for s in ("1e10", "1e30", "1e100")]
    slow_ind = _ratios(law(_SLOW), ("1e100", "1e300", "1e1000", "1e3000"))
    gaps = [float(2 - r) for r in slow_lib + slow_ind[1:]]
    logs = [10, 30, 100, 300, 1000, 3000]
    # 1 - c/log k: the gap falls monotonically, gap x log10(sigma) roughly constant
    slow_ok = (all(a > b > 0 for a, b in zip(gaps, gaps[1:])) and abs(float(slow_ind[0] - slow_lib[-1])) < 1e-12
               and max(g * l for g, l in zip(gaps[2:], logs[2:])) < 1.5 * min(g * l for g, l in zip(gaps[2:], logs[2:])))
    triples = {e: [f"{m}e{e}" for m in (1, 2, 4)] for e in (30, 100)}
    lp2, lp3 = log_periodic_law(math.log(2)), log_periodic_law(math.log(3))
    spread2 = {e: float(max(r) - min(r)) for e, r in ((e, _ratios(lp2, s)) for e, s in triples.items())}
    r3 = {e: _ratios(lp3, s) for e, s in triples.items()}
    spread3 = {e: float(max(r) - min(r)) for e, r in r3.items()}
    lp2_ok = all(v < 1e-9 for v in spread2.values())
    lp3_ok = all(v > 0.1 for v in spread3.values())
    slow_text = (f"{_SLOW} (A = lim S/k^alpha = {st_slow.A}, power_law = {st_slow.power_law}): F_eff/sigma = "
                 + ", ".join(f"{float(r):.6f}" for r in slow_lib + slow_ind[1:])
                 + " at sigma = 1e10, 1e30, 1e100 (nsim_theory.exact), 1e300, 1e1000, 1e3000 (independent route)")
    return Outcome(
        "F_eff/sigma = S~(k)/S(k) ~ q S(k/q)/S(k), so it tends to b iff S(k)/S(k/q) tends to q/b ('~': the ratio "
        "tends to 1 as k -> oo). That is regular variation along the ratio 1/q: S = k^alpha L(k), L(k/q)/L(k) -> 1, "
        "alpha = 1 - log b/log q. It admits every regularly varying S (slowly varying factors: log k, log log k) and "
        "log q-periodic S, and excludes S whose ratio oscillates (another period) or drifts; for q = 1 every S gives "
        "b = 1. Slowly varying factors make the approach slow: 1 - O(1/log k).", (
            symbolic("strong_regime of the log-stiffening law: S is not asymptotically A k^alpha (A = 0) while "
                     "b = q^(1-alpha) is finite (printed form: no limit then)", f"A = {st_slow.A}, b = {st_slow.b}",
                     bool(st_slow.power_law)),
            numeric("F_eff/sigma of the log-stiffening law far into the strong regime (printed form: no limit)",
                    slow_text, not slow_ok),
            symbolic("sympy: L(k/q)/L(k) -> 1 for L = log k, 1/log k, log log k; phi(log k - log q) = phi(log k) for a "
                     "log q-periodic phi; no limit for period log 3 (q = 1/2)",
                     f"{lims}; periodic residual {per_q}; period log 3: {per_3}", sym_ok, "corrected"),
            numeric("|F_eff/sigma / b - 1| at sigma = 1e10, 1e30, 1e100 (nsim_theory.exact), pure power laws",
                    f"{ {n: ', '.join(f'{float(v):.1e}' for v in vs) for n, vs in power.items()} }"
                    + (f"; {'; '.join(sorted(routes))}" if routes else ""), power_ok, "corrected"),
            numeric("slowly varying factor: F_eff/sigma -> 2 monotonically, 2 - F_eff/sigma ~ c/log sigma",
                    slow_text + "; gap x log10(sigma) = " + ", ".join(f"{g * l:.3f}" for g, l in zip(gaps, logs)),
                    slow_ok, "corrected"),
            numeric("log-periodic S with period log 2 = log(1/q) (converges to sqrt 2) and log 3 (no limit): spread of "
                    "F_eff/sigma over sigma = {1,2,4} x 1e30 and x 1e100, independent route",
                    f"period log 2: {spread2}; period log 3: {spread3} (values at 1e100: "
                    + ", ".join(f"{float(r):.4f}" for r in r3[100]) + ")", lp2_ok and lp3_ok, "corrected")),
        r"F_{eff}/\sigma \to b \iff S(k)/S(k/q) \to q/b \iff S(k) = k^{\alpha} L(k),\ L(k/q)/L(k) \to 1"
        r"\ (k\to\infty),\ \alpha = 1 - \log b/\log q:\ \text{every regularly varying } S\ (k^\alpha \times "
        r"\log k, \log\log k, \dots) \text{ and } k^\alpha \phi(\log k),\ \phi\ \log(1/q)\text{-periodic};"
        r"\ q = 1 \Rightarrow b = 1",
        details={"slow": {"law": _SLOW, "ratios": [str(r) for r in slow_lib + slow_ind[1:]]},
                 "log_periodic_spread": {"log 2": spread2, "log 3": spread3}})
