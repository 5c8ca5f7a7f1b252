"""An independent model of an optical-tweezer pull (SI §1.1, §4), written for the tests.

A bead in a trap of stiffness k is dragged by a stage at speed v through a medium whose
probe force at local prestrain x0 is the odd two-spring response
F(u) = [f(x0 + u) − f(x0 − u)] / 2 (u: the bead's displacement in the medium). Force balance
k D = F(u) with v t = u + D gives V(t) = D / β. The trace is built by walking u on a fine grid
(t(u) is explicit) and sampling it uniformly in t, so no root finder of the project's own is
involved. Two media:

* ``"exp"``: f(x) = k0 L (exp(x/L) − 1), so F(u) = k0 L e^(x0/L) sinh(u/L), k_lin = k0 e^(x0/L);
* ``"pole"``: a worm-like-chain-like spring with a pole at x = L,
  f(x) = (k0 L / 1.5) [1 / (4 (1 − x/L)²) − 1/4 + x/L], f'(0) = k0.

Every drag stops at the force where the unstressed medium's k_nl reaches ``top`` · k0, as the
docs' remote reference needs. Instrument faults are added on request: a constant QPD offset
(a fraction of the largest |V|), a rest before the pull and after it (the stage stands still,
V stays at its level), inverted polarity.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq

K0 = 10.0                   # pN/um, the unstressed medium's stiffness
LENGTH = {"exp": 0.2, "pole": 1.0}  # um


def medium(law: str):
    """(F(u, x0), k_lin(x0), largest prestrain) of a medium law."""
    L = LENGTH[law]
    if law == "exp":
        return (lambda u, x0: K0 * L * np.exp(x0 / L) * np.sinh(u / L),
                lambda x0: K0 * math.exp(x0 / L), math.inf)
    c = K0 * L / 1.5

    def f(x):
        return c * (0.25 / (1 - x / L) ** 2 - 0.25 + x / L)

    return (lambda u, x0: 0.5 * (f(x0 + u) - f(x0 - u)),
            lambda x0: (c / L) * (0.5 / (1 - x0 / L) ** 3 + 1.0), L)


def prestrain(law: str, ratio: float) -> float:
    """x0 with k_lin(x0) = ratio · k0."""
    _, klin, top = medium(law)
    if law == "exp":
        return LENGTH[law] * math.log(ratio)
    return brentq(lambda x: klin(x) / K0 - ratio, 0.0, top * (1 - 1e-9))


def force_target(law: str, top: float) -> float:
    """The force where the unstressed medium's k_nl reaches top · k0."""
    F, _, lim = medium(law)
    L = LENGTH[law]
    if law == "exp":
        return K0 * L * math.sqrt(top ** 2 - 1.0)
    h = 1e-7
    u = brentq(lambda u: (F(u + h, 0.0) - F(u - h, 0.0)) / (2 * h) - top * K0, 0.0, lim * 0.9999)
    return float(F(u, 0.0))


def pull_trace(law: str, ratio: float, *, noise: float, seed: int, k_trap: float = 30.0,
               v_stage: float = 1.0, beta: float = 1.0, samples: int = 2000, top: float = 60.0,
               offset: float = 0.0, rest_before: float = 0.0, rest_after: float = 0.0,
               invert: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """(time_s, voltage_V, true k_lin in pN/um) of one pull at stiffening ratio k_lin/k0 = ratio."""
    F, klin, lim = medium(law)
    x0 = prestrain(law, ratio) if ratio > 1 else 0.0
    Ft = force_target(law, top)
    hi = (lim - x0) * (1 - 1e-9) if math.isfinite(lim) else 50 * LENGTH[law]
    u_end = brentq(lambda u: F(u, x0) - Ft, 0.0, hi)
    u = np.linspace(0.0, u_end, 200_001)
    D = F(u, x0) / k_trap
    tu = (u + D) / v_stage
    T = rest_before + tu[-1] + rest_after
    t = np.linspace(0.0, T, samples)
    V = np.interp(np.clip(t - rest_before, 0.0, tu[-1]), tu, D) / beta
    vmax = float(np.max(np.abs(V)))
    gen = np.random.default_rng(seed)
    V = V + offset * vmax + noise * vmax * gen.standard_normal(samples)
    return t, (-V if invert else V), float(klin(x0))


def true_slope(k_lin: float, k_trap: float, v_stage: float = 1.0, beta: float = 1.0) -> float:
    """dV/dt at the start of the pull: beta V' = v k_lin / (k_trap + k_lin)."""
    return v_stage * k_lin / (k_trap + k_lin) / beta
