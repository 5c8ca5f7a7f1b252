"""Synthetic measurements with a known answer: traces, remote curves and a bulk ramp from a Law.

Physical units from the law's own: a force F = F_s·f (``force_scale_pN``), an
extension x = L_s·u with L_s = F_s f'(0) / k0 so the unstressed probe stiffness is
``k0_pN_per_um``, a bulk stress σ = S·f(γ/γ_s) (``stress_scale_Pa``). A location at
true local stress σ_loc has springs at tension σ_loc / S; its probe curve is the
two-spring response [f(x0+u) − f(x0−u)]/2 about x0 = f⁻¹(σ_loc/S) (SI §4), pulled
through a trap of stiffness k by a stage at speed v, and read as a noisy QPD voltage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..errors import DomainError, LawError
from ..laws import Law, as_law
from ._calibration import calibrate, macro_modulus
from ._io import atomic_directory, write_csv
from ._reference import ReferenceCurve, reference_from_arrays
from ._traces import TraceSetup

__all__ = ["SyntheticData", "make_synthetic", "effective_force_law", "power_law_field", "model_a", "strong_regime_a"]


def solve_increasing(g: Callable[[np.ndarray], np.ndarray], target: np.ndarray, lo: np.ndarray,
                      hi: np.ndarray, iters: int = 64) -> np.ndarray:
    """Vectorised bisection of g(u) = target for g increasing on [lo, hi]."""
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    with np.errstate(all="ignore"):
        for _ in range(iters):
            mid = 0.5 * (lo + hi)
            up = g(mid) < target
            lo = np.where(up, mid, lo)
            hi = np.where(up, hi, mid)
    return 0.5 * (lo + hi)


def bracket_increasing(g: Callable[[np.ndarray], np.ndarray], target: np.ndarray, sign: float,
                       limit: float) -> np.ndarray:
    """An end u (same sign as ``sign``) with g(u) beyond target, doubling from ±1 inside ``limit``."""
    u = np.full(np.shape(target), sign * min(1.0, 0.5 * abs(limit)))
    with np.errstate(all="ignore"):
        for _ in range(2000):
            gv = g(u)
            need = (gv < target) if sign > 0 else (gv > target)
            need &= np.isfinite(gv) | np.isnan(gv)
            if not need.any():
                return u
            step = np.where(np.isfinite(limit), 0.5 * (u + limit), 2 * u) if math.isfinite(limit) else 2 * u
            u = np.where(need, step, u)
    raise DomainError("no bracket found: the target lies beyond the range of the law")


def _finv(law: Law, sigma: np.ndarray) -> np.ndarray:
    s = np.asarray(sigma, dtype=float)
    lo_dom, hi_dom = law.domain
    out = np.zeros_like(s)
    pos, neg = s > 0, s < 0
    if pos.any():
        hi = bracket_increasing(law.np.f, s[pos], +1.0, hi_dom)
        out[pos] = solve_increasing(law.np.f, s[pos], np.zeros(pos.sum()), hi)
    if neg.any():
        lo = bracket_increasing(law.np.f, s[neg], -1.0, lo_dom)
        if np.any(law.np.f(lo) > s[neg]):
            raise DomainError(f"stress {s[neg].min():g} is below the law's smallest tension")
        out[neg] = solve_increasing(law.np.f, s[neg], lo, np.zeros(neg.sum()))
    return out


def effective_force_law(law: Law, sigma: np.ndarray) -> np.ndarray:
    """F_eff(σ) = f̃((f̃')⁻¹(f'(f⁻¹(σ)))) in the law's units (NaN where f'(f⁻¹(σ)) <= k0)."""
    s = np.atleast_1d(np.asarray(sigma, dtype=float))
    x0 = _finv(law, s)
    k = law.np.df(x0)
    out = np.full(s.shape, np.nan)
    ok = k > law.k0 * (1 + 1e-12)
    if ok.any():
        m = min(-law.domain[0], law.domain[1])
        y_hi = bracket_increasing(law.np.dodd, k[ok], +1.0, m)
        y = solve_increasing(law.np.dodd, k[ok], np.zeros(ok.sum()), y_hi)
        out[ok] = law.np.odd(y)
    return out


def model_a(law: Law, ratio, force_scale_pN: float, stress_scale_Pa: float) -> np.ndarray:
    """a(R) of the generator, derived from its two models, not from :func:`calibrate`.

    The bulk ramp is σ = S f(γ), so K/K0 = f'(γ)/k0 = R at σ(R) = S·S(R k0) with
    S(k) = f(f'⁻¹(k)); the remote probe curve is F = F_s f̃(u), k_nl/k0 = f̃'(u)/k0 = R at
    F(R) = F_s·S̃(R k0). So a(R) = σ(R)/F(R) = (S/F_s)·S(R k0)/S̃(R k0) (SI Eqs. 27-28), which
    tends to (S/F_s)/b in the strong regime (corrected Eq. 30). A location at local stress
    σ with k_lin/k0 = R has exactly σ = a(R)·F_eff, so NSIM's constant a is right there
    to the extent a(R) is flat.
    """
    k = np.atleast_1d(np.asarray(ratio, dtype=float)) * law.k0
    m_odd = min(-law.domain[0], law.domain[1])
    x = solve_increasing(law.np.df, k, np.zeros(k.size), bracket_increasing(law.np.df, k, 1.0, law.domain[1]), iters=200)
    y = solve_increasing(law.np.dodd, k, np.zeros(k.size), bracket_increasing(law.np.dodd, k, 1.0, m_odd), iters=200)
    return stress_scale_Pa / force_scale_pN * np.asarray(law.np.f(x), float) / np.asarray(law.np.odd(y), float)


def strong_regime_a(law: Law, force_scale_pN: float, stress_scale_Pa: float) -> float:
    """lim a(R) = (S/F_s)/b with b = q^(1-α) from :func:`nsim_theory.symbolic.strong_regime`."""
    from ..symbolic import strong_regime
    try:
        b = float(strong_regime(law).b)
    except (TypeError, ValueError, ArithmeticError, TimeoutError, NotImplementedError):
        b = math.nan
    if not (math.isfinite(b) and b > 0):
        return float(model_a(law, 1e6, force_scale_pN, stress_scale_Pa)[0])
    return stress_scale_Pa / force_scale_pN / b


def power_law_field(r_um: np.ndarray, sigma0_Pa: float, r0_um: float, exponent: float) -> np.ndarray:
    """σ(r) = σ0 (r / r0)^(−exponent)."""
    return sigma0_Pa * (np.asarray(r_um, dtype=float) / r0_um) ** (-exponent)


@dataclass(frozen=True)
class SyntheticData:
    """A synthetic experiment and its answer (units in the names)."""

    law: Law
    traces: dict[str, tuple[np.ndarray, np.ndarray]] = field(repr=False)
    setups: dict[str, TraceSetup] = field(repr=False)
    locations: dict[str, np.ndarray] = field(repr=False)      # location_id, role, trace_id, r_um
    macro: dict[str, np.ndarray] = field(repr=False)          # strain, stress_Pa
    truth: dict[str, np.ndarray] = field(repr=False)          # per cell location
    a_exact_Pa_per_pN: float = math.nan      # the model's a(R), geometric mean over R = 1.5..R_top (no calibrate())
    a_asymptotic_Pa_per_pN: float = math.nan  # lim a(R) = (S/F_s)/b, b from the law's strong regime
    exact_reference: ReferenceCurve | None = field(default=None, repr=False)
    a_calibrated_exact_Pa_per_pN: float = math.nan  # calibrate() on the noise-free curves, for comparison
    force_scale_pN: float = 5.0
    stress_scale_Pa: float = 10.0
    ratio_top: float = math.nan               # stiffening ratio the drags and the bulk ramp reach

    def a_of_ratio(self, ratio) -> np.ndarray:
        """The generator's exact a(R) = σ(R)/F(R) at equal stiffening ratio R (see :func:`model_a`)."""
        return model_a(self.law, ratio, self.force_scale_pN, self.stress_scale_Pa)

    def a_over(self, lo: float, hi: float, points: int = 200) -> float:
        """exp(mean ln a(R)) over R log-uniform in [lo, hi]: the exact a a calibration over that range finds."""
        R = np.geomspace(lo, hi, points)
        return float(np.exp(np.mean(np.log(self.a_of_ratio(R)))))

    def write(self, directory: str | Path) -> Path:
        """Write ``traces/<id>.csv``, ``locations.csv``, ``macro.csv``, ``truth.csv`` atomically."""
        with atomic_directory(directory) as tmp:
            (tmp / "traces").mkdir()
            for tid, (t, v) in self.traces.items():
                write_csv(tmp / "traces" / f"{tid}.csv", {"time_s": t, "voltage_V": v})
            loc = dict(self.locations)
            ids = list(loc["trace_id"])
            loc["v_stage_um_per_s"] = [self.setups[i].stage_speed_um_per_s for i in ids]
            loc["beta_um_per_V"] = [self.setups[i].beta_um_per_V for i in ids]
            loc["k_trap_pN_per_um"] = [self.setups[i].trap_stiffness_pN_per_um for i in ids]
            write_csv(tmp / "locations.csv", loc)
            write_csv(tmp / "macro.csv", self.macro)
            write_csv(tmp / "truth.csv", self.truth)
        return Path(directory)


def make_synthetic(law: Law | str, r_um: Sequence[float], stress_Pa: Sequence[float] | Callable, *,
                   n_remote: int = 10, force_scale_pN: float = 5.0, k0_pN_per_um: float = 10.0,
                   stress_scale_Pa: float = 10.0, strain_scale: float = 1.0,
                   force_target_pN: float | None = None, stiffening_target: float = 30.0,
                   setup: TraceSetup | None = None, samples: int = 4000, noise: float = 0.002,
                   macro_noise: float = 0.01, macro_points: int = 120, heterogeneity: float = 0.0,
                   rng: np.random.Generator | int | None = 0) -> SyntheticData:
    """Generate remote and near-cell traces plus a bulk strain ramp from ``law``.

    Parameters
    ----------
    r_um, stress_Pa
        Distances of the near-cell locations and their true local stress (an array or
        a callable of r); 0 is an unstressed control, < 0 compression.
    force_target_pN
        Force at which every drag stops; default: where the remote k_nl reaches
        ``stiffening_target`` × k0.
    noise
        Gaussian QPD noise, as a fraction of each trace's largest voltage.
    macro_noise
        Multiplicative (log-normal) noise of the bulk stress.
    heterogeneity
        Log-normal spread of the local stiffness scale between locations (a vertical
        shift of k_nl(F), as in SI Fig. 3).
    """
    law = as_law(law)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    setup = setup or TraceSetup(1.0, 1.0, 100.0)
    r = np.asarray(r_um, dtype=float)
    sig_loc = np.asarray(stress_Pa(r) if callable(stress_Pa) else stress_Pa, dtype=float)
    if sig_loc.shape != r.shape:
        raise LawError("stress_Pa must give one stress per distance")
    Fs, S = float(force_scale_pN), float(stress_scale_Pa)
    Ls = Fs * law.k0 / k0_pN_per_um
    m_odd = min(-law.domain[0], law.domain[1])
    if force_target_pN is None:
        y = solve_increasing(law.np.dodd, np.array([stiffening_target * law.k0]), np.zeros(1),
                              bracket_increasing(law.np.dodd, np.array([stiffening_target * law.k0]), 1.0, m_odd))
        force_target_pN = float(Fs * law.np.odd(y)[0])
    Ft = float(force_target_pN)
    traces: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    setups: dict[str, TraceSetup] = {}
    vs, beta, kt = setup.stage_speed_um_per_s, setup.beta_um_per_V, setup.trap_stiffness_pN_per_um

    def drag(x0: float, h: float) -> tuple[np.ndarray, np.ndarray]:
        lo_dom, hi_dom = law.domain
        umax = min(hi_dom - x0, x0 - lo_dom) * (1 - 1e-12)

        def Flaw(u):
            return 0.5 * (law.np.f(x0 + u) - law.np.f(x0 - u))

        u_end = float(solve_increasing(Flaw, np.array([Ft / Fs]), np.zeros(1),
                                        bracket_increasing(Flaw, np.array([Ft / Fs]), 1.0, umax))[0])
        t_end = (Ls * h * u_end + Ft / kt) / vs
        t = np.linspace(0.0, t_end, samples)
        # solve Ls h u + Fs Flaw(u) / k = v t for u on [0, u_end]
        g = lambda u: Ls * h * u + Fs * Flaw(u) / kt
        u = solve_increasing(g, vs * t, np.zeros(samples), np.full(samples, u_end * (1 + 1e-9)))
        D = Fs * Flaw(u) / kt
        V = D / beta
        V = V + gen.standard_normal(samples) * noise * float(np.max(np.abs(V)))
        return t, V

    loc_id, role, trace_id, rr = [], [], [], []
    for i in range(n_remote):
        h = float(math.exp(heterogeneity * gen.standard_normal()))
        tid = f"remote_{i + 1:02d}"
        traces[tid] = drag(0.0, h)
        setups[tid] = setup
        loc_id.append(tid); role.append("remote"); trace_id.append(tid); rr.append(math.nan)
    x0s = _finv(law, sig_loc / S)
    hs = np.exp(heterogeneity * gen.standard_normal(r.size))
    for i, (x0, h) in enumerate(zip(x0s, hs)):
        tid = f"cell_{i + 1:02d}"
        traces[tid] = drag(float(x0), float(h))
        setups[tid] = setup
        loc_id.append(tid); role.append("cell"); trace_id.append(tid); rr.append(float(r[i]))
    locations = {"location_id": np.array(loc_id, dtype=object), "role": np.array(role, dtype=object),
                 "trace_id": np.array(trace_id, dtype=object), "r_um": np.array(rr)}
    # bulk ramp up to the same stiffening ratio as the micro curves reach
    R_top = float(law.np.dodd(solve_increasing(
        lambda y: Fs * law.np.odd(y), np.array([Ft]), np.zeros(1),
        bracket_increasing(lambda y: Fs * law.np.odd(y), np.array([Ft]), 1.0, m_odd)))[0] / law.k0)
    x_top = float(solve_increasing(law.np.df, np.array([R_top * law.k0]), np.zeros(1),
                                    bracket_increasing(law.np.df, np.array([R_top * law.k0]), 1.0, law.domain[1]))[0])
    x_lin = float(_finv(law, np.array([1e-3]))[0])
    strain = np.geomspace(x_lin, x_top, macro_points) * strain_scale
    stress = S * law.np.f(strain / strain_scale)
    stress_noisy = stress * np.exp(macro_noise * gen.standard_normal(strain.size))
    macro = {"strain": np.concatenate([[0.0], strain]), "stress_Pa": np.concatenate([[0.0], stress_noisy])}
    # the answer
    k_true = k0_pN_per_um / hs * law.np.df(x0s) / law.k0
    F_eff = Fs * effective_force_law(law, sig_loc / S)
    # the exact a from the generator's own models (model_a), and, for comparison only, what
    # calibrate() makes of the noise-free curves
    a_ex = float(np.exp(np.mean(np.log(model_a(law, np.geomspace(1.5, R_top, 200), Fs, S)))))
    a_asym = strong_regime_a(law, Fs, S)
    yy = np.concatenate([[0.0], np.geomspace(1e-4, 1.0, 400)]) * u_top(law, Ft / Fs, m_odd)
    ref = reference_from_arrays(Fs * law.np.odd(yy), k0_pN_per_um * law.np.dodd(yy) / law.k0)
    cal_exact = calibrate(ref, macro_modulus(strain, stress), n_boot=0)
    a_cal = cal_exact.a_Pa_per_pN if cal_exact.success else math.nan
    applies = (sig_loc > 0) & np.isfinite(F_eff) & (F_eff <= Ft)
    ratio_true = law.np.df(x0s) / law.k0
    truth = {"location_id": np.array(loc_id[n_remote:], dtype=object), "r_um": r,
             "stress_true_Pa": sig_loc, "k_lin_true_pN_per_um": k_true, "ratio_true": ratio_true,
             "F_eff_true_pN": F_eff, "stress_nsim_exact_Pa": a_ex * F_eff, "applies_true": applies}
    return SyntheticData(law, traces, setups, locations, macro, truth, a_ex, a_asym, ref, a_cal, Fs, S, R_top)


def u_top(law: Law, target: float, m_odd: float) -> float:
    """The extension where the odd part f̃ reaches ``target``."""
    return float(solve_increasing(law.np.odd, np.array([target]), np.zeros(1),
                                   bracket_increasing(law.np.odd, np.array([target]), 1.0, m_odd))[0])
