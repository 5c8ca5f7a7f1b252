"""SI §2 Eq. 1 (the exponential spring) and main-text Eq. 1 (sigma = a F_eff)."""

from __future__ import annotations

import mpmath
import sympy as sp

from ..exact import feff_exact
from ._core import Outcome, claim, numeric, symbolic
from ._tools import DPS, chain, fmt, law, strong, zero


@claim("si.2.eq1", "SI §2 Eq. 1",
       "f(x) = exp(mu x) - 1 gives k_nl = df/dx proportional to f at large forces")
def _si2_eq1() -> Outcome:
    lw = law("exponential")
    with mpmath.workdps(DPS):
        rows = {}
        for x in ("0.2", "0.5", "1"):
            xx = mpmath.mpf(x)
            rows[x] = mpmath.diff(lw.mp.odd, xx) / (50 * lw.mp.odd(xx))
    return Outcome("f' = mu (f + 1) exactly; for the probe k_nl = mu sqrt(1 + F^2), so k_nl/(mu F) -> 1", (
        symbolic("sympy: f' - mu (f + 1) for exp(50x) - 1", "residual 0", zero(lw.df - 50 * (lw.f + 1))),
        numeric("k_nl/(mu F) with k_nl by mpmath.diff of f~, at x = 0.2, 0.5, 1",
                {x: fmt(r - 1, 3) + " from 1" for x, r in rows.items()}, abs(rows["1"] - 1) < 1e-20)))


@claim("main.eq1", "main text Eq. 1", r"\sigma_{loc} \approx a F_{eff}\ \text{for } k_{lin} \gg k_0")
def _main_eq1() -> Outcome:
    rows = {}
    names = ("exponential", "wlc", "powerlaw_buckling")
    sym_b = {}
    for name in names:
        lw, st = law(name), strong(name)
        sym_b[name] = sp.simplify(st.b - st.q ** (1 - st.alpha))
        with mpmath.workdps(DPS):
            weak = float(feff_exact(lw, 1e-6 * lw.k0, 20).ratio)
            strong_lib = float(feff_exact(lw, 1e9 * lw.k0, 20).ratio)
            strong_ind = float(chain(lw, 1e9 * lw.k0).feff / mpmath.mpf(1e9 * lw.k0))
        rows[name] = (1 / float(st.b), 1 / strong_lib, 1 / strong_ind, 1 / weak)
    return Outcome("a = 1/b = q^(alpha-1); sigma/F_eff reaches it only in the strong regime, as stated", (
        symbolic("sympy: b = lim F_eff/sigma = q^(1-alpha) from the limits c, q, alpha", sym_b,
                 all(v == 0 for v in sym_b.values())),
        numeric("a = 1/b vs sigma/F_eff at sigma = 1e9 k0 (nsim_theory.exact / independent route; at 1e-6 k0 in "
                "brackets)", {n: f"{a:.4f} vs {s:.4f}/{i:.4f} ({w:.2g})" for n, (a, s, i, w) in rows.items()},
                all(abs(a - s) / a < 5e-3 and abs(a - i) / a < 5e-3 and abs(a - w) / a > 0.5
                    for a, s, i, w in rows.values()))),
                   details={n: {"a_predicted": a, "a_strong": s, "a_weak": w} for n, (a, s, _, w) in rows.items()})
