"""The strong-regime 'iff' of SI §4.3.3, derived: which S make F_eff/sigma tend to a limit."""

from __future__ import annotations

import mpmath
import sympy as sp

from ..exact import feff_exact
from ._core import Outcome, numeric, symbolic
from ._tools import DPS, k_, law, strong


def iff_outcome() -> Outcome:
    rows = {}
    for name in ("exponential", "wlc", "powerlaw_buckling", "quintic"):
        st = strong(name)
        with mpmath.workdps(DPS):
            r = feff_exact(law(name), "1e9", 20).ratio
        rows[name] = (float(r), float(st.b))
    if_ok = all(abs(r - b) < 5e-3 for r, b in rows.values())
    alpha, eps, q = sp.Symbol("alpha", positive=True), sp.Rational(1, 10), sp.Rational(1, 2)
    S = k_ ** alpha * (1 + eps * sp.cos(2 * sp.pi * sp.log(k_) / sp.log(q)))
    b = q ** (1 - alpha)
    residual = sp.simplify(sp.expand_log(S - q / b * S.subs(k_, k_ / q), force=True))
    return Outcome("'if': F_eff/sigma -> q^(1-alpha); 'only if' fails: a log-periodic S solves Eq. 33 too", (
        numeric("F_eff/sigma at sigma = 1e9 (nsim_theory.exact) vs b = q^(1-alpha)",
                {n: f"{r:.4f}/{b:.4f}" for n, (r, b) in rows.items()}, if_ok),
        symbolic("sympy: S = k^alpha (1 + cos(2 pi log k/log q)/10) in S(k) - (q/b) S(k/q) (printed 'only if' "
                 "says no such S)", residual, residual != 0),
        symbolic("the same residual, for the corrected form (log-periodic S allowed)", residual, residual == 0,
                 "corrected"),
        numeric("F_eff/sigma -> b on the power laws, for the corrected form", {n: f"{r:.4f}" for n, (r, _) in rows.items()},
                if_ok, "corrected")),
                   r"F_{eff}/\sigma \to b \iff S(k) \sim k^\alpha \phi(\log k),\ \phi\ \log q\text{-periodic};"
                   r"\ b = q^{1-\alpha}")
