"""The theory's route (SI §4): the spring law's own two-spring k_nl(F) as a reference curve
(:func:`theory_reference`) and its exact F_eff at a stiffening ratio k_lin / k0
(:func:`theory_feff`, by :func:`nsim_theory.numeric.evaluate`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

from nsim_theory import Law, as_law
from nsim_theory.errors import DomainError
from nsim_theory.inference import ReferenceCurve, reference_from_arrays
from nsim_theory.numeric import NOT_CONVERGED, OK, SOFTENED, evaluate

__all__ = ["theory_reference", "theory_feff"]


def theory_reference(law: Law | str, k0: float, *, points: int = 400, k_ratio_max: float = 1e7,
                     **law_params: float) -> ReferenceCurve:
    """The spring law's own two-spring k_nl(F) (SI §4: F = f̃(x), k_nl = f̃'(x), f̃ the odd
    part of f), scaled to the lattice's ``k0``: the reference of the theory's route. Exact at
    every tabulated point (no inversion); tabulated up to k_nl / k0 = ``k_ratio_max``."""
    law = as_law(law, **law_params)
    lo, hi = law.domain
    xmax = min(-lo, hi)
    kt0 = float(law.np.dodd(np.array([0.0]))[0])
    # grow the extension until the stiffening ratio reaches k_ratio_max (or the domain ends)
    top = 1.0 if not math.isfinite(xmax) else 0.999 * xmax
    seen = []                               # the stiffening ratios met on the way: a softening law never exceeds 1
    with np.errstate(all="ignore"):
        for _ in range(200):
            kk = float(np.asarray(law.np.dodd(np.array([top])))[0])
            if math.isfinite(kk) and kk > 0:
                seen.append(kk / kt0)
            if not math.isfinite(kk) or kk / kt0 > k_ratio_max:
                top *= 0.7
            elif kk / kt0 < k_ratio_max / 10 and (not math.isfinite(xmax) or top < 0.99 * xmax):
                top = top * 1.5 if not math.isfinite(xmax) else min(top * 1.5, 0.999 * xmax)
            else:
                break
        x = np.concatenate([[0.0], np.geomspace(top * 1e-6, top, points)])
        F = np.asarray(law.np.odd(x), dtype=float)
        k = np.asarray(law.np.dodd(x), dtype=float) * (k0 / kt0)
    good = np.isfinite(F) & np.isfinite(k) & (k > 0)
    F, k = F[good], k[good]
    ratios = np.concatenate([seen, k / k0]) if len(k) else np.asarray(seen)
    if len(ratios) and ratios.max() <= 1.0 and ratios.min() < 1.0 - 1e-9:
        raise DomainError(f"{law.f} softens (the slope f~' of its odd part falls below f~'(0) and never rises "
                          "above it): NSIM reads stress from stiffening, k_lin > k0, so it has no answer with "
                          "this law")
    keep = np.concatenate([[True], np.diff(F) > 0])
    return reference_from_arrays(F[keep], k[keep], k0_err_pN_per_um=0.0)


def theory_feff(law: Law | str, k_ratio: np.ndarray, **law_params: float) -> tuple[np.ndarray, np.ndarray]:
    """F_eff of the spring law at stiffening ratios ``k_lin / k0`` (the theory's route).

    The ratio maps to the 1D spring's k_lin = ratio · f'(0), that to the 1D tension
    σ₁ = f(f'⁻¹(k_lin)) (bracketed root), and F_eff(σ₁) = f̃((f̃')⁻¹(f'(f⁻¹(σ₁)))) comes from
    :func:`nsim_theory.numeric.evaluate`. Returns ``(F_eff, status)`` with NaN and a nonzero
    :data:`nsim_theory.numeric.STATUS_MESSAGES` code where it does not exist (ratio <= 1:
    ``SOFTENED``)."""
    law = as_law(law, **law_params)
    ratio = np.atleast_1d(np.asarray(k_ratio, dtype=float))
    f0 = float(law.k0)
    sig1 = np.full(ratio.shape, np.nan)
    status = np.full(ratio.shape, OK, dtype=np.int8)
    lo, hi = law.domain
    for i, q in enumerate(ratio):
        if not (math.isfinite(q) and q > 1.0):
            status[i] = SOFTENED
            continue
        target = q * f0
        g = lambda x: float(law.np.df(np.array([x]))[0]) - target  # noqa: E731
        b = 1.0 if not math.isfinite(hi) else 0.5 * hi
        with np.errstate(all="ignore"):
            for _ in range(200):
                gb = g(b)
                if math.isfinite(gb) and gb > 0:
                    break
                b = b * 2 if not math.isfinite(hi) else 0.5 * (b + hi)
            try:
                x = brentq(g, 0.0, b, xtol=1e-300, rtol=1e-15, maxiter=400)
                sig1[i] = float(law.np.f(np.array([x]))[0])
            except (ValueError, RuntimeError):
                status[i] = NOT_CONVERGED
    ok = status == OK
    feff = np.full(ratio.shape, np.nan)
    if ok.any():
        res = evaluate(law, sig1[ok], errors="flag")
        feff[ok] = np.where(res.usable, res.feff, np.nan)
        st = status[ok]
        st[~res.usable] = res.status[~res.usable]
        status[ok] = st
    return feff, status
