"""NSIM's method error in every stress interval, on curves with a known a(R).

The data here are written from the exponential spring f(x) = exp(50x) − 1 in closed form, not by the
project's generator: the remote probe F = F_s sinh(50u), k_nl = k0 cosh(50u); the bulk ramp
σ = S(exp(50γ) − 1); a location at stiffening ratio R has k_lin = R k0 and σ_in = S(R − 1). So
F_eff = F_s √(R² − 1) and the exact local factor is a(R) = (S/F_s) √((R − 1)/(R + 1)), which runs
from 0.36 (S/F_s) at R = 1.3 to 0.95 (S/F_s) at R = 20: one constant a misses σ_in by up to a
factor 2.5 at small R. The curves reach R = 60, a factor 2 in F beyond the stiffest point.
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from nsim_theory import Law
from nsim_theory.inference._synthetic import model_a, strong_regime_a
from nsim_theory.inference import (Calibration, calibrate, infer_stress, macro_modulus, method_error,
                                   reference_from_arrays, regime_of, theory_local_factor)

FS, S, K0 = 5.0, 10.0, 10.0          # pN, Pa, pN/um: S/F_s = 2 Pa/pN
RATIOS = np.array([1.3, 1.5, 1.8, 2.2, 4.0, 20.0])


def a_exact(R):
    return S / FS * np.sqrt((R - 1) / (R + 1))


def curves(macro_noise=0.01, top=60.0, macro_top=None, seed=1):
    """The remote reference up to k_nl = top·k0 and a noisy bulk ramp up to K/K0 = macro_top (default top)."""
    u = np.concatenate([[0.0], np.geomspace(1e-4, 1.0, 400)]) * math.acosh(top) / 50
    ref = reference_from_arrays(FS * np.sinh(50 * u), K0 * np.cosh(50 * u))
    gamma = np.geomspace(2e-5, math.log(macro_top or top) / 50, 120)
    rng = np.random.default_rng(seed)
    stress = S * np.expm1(50 * gamma) * np.exp(macro_noise * rng.standard_normal(gamma.size))
    return ref, macro_modulus(gamma, stress)


@pytest.fixture(scope="module")
def setting():
    ref, mac = curves()
    cal = calibrate(ref, mac, n_boot=50, rng=0)
    k = RATIOS * K0
    sm = infer_stress(np.arange(1.0, RATIOS.size + 1), k, 0.003 * k, ref, cal, law="exponential")
    return ref, mac, cal, sm


def test_the_input_stress_is_covered_where_the_method_error_dominates(setting):
    *_, sm = setting
    sigma_in = S * (RATIOS - 1)
    assert np.all(sm.applies), sm.flag
    s = sm.stress_Pa
    method = np.log(s / sm.stress_method_low_Pa)
    meas = np.log(s / sm.stress_meas_low_Pa)
    dominated = method >= 3 * meas
    assert dominated.sum() >= 3, (method, meas)                  # at R = 1.3 .. 2.2 here
    assert np.all((sm.stress_low_Pa <= sigma_in) & (sigma_in <= sm.stress_high_Pa)), (sm.stress_low_Pa, sigma_in)
    # there the measurement part alone misses the input stress: the method term does the covering
    assert not np.any(dominated & (sm.stress_meas_low_Pa <= sigma_in) & (sigma_in <= sm.stress_meas_high_Pa))
    widen = np.log(sm.stress_high_Pa / sm.stress_low_Pa) - np.log(sm.stress_meas_high_Pa / sm.stress_meas_low_Pa)
    assert np.all(widen[dominated] > 0.3), widen
    # and the total interval holds the measurement part (NSIM's own value stays covered)
    assert np.all((sm.stress_low_Pa <= sm.stress_meas_low_Pa) & (sm.stress_meas_high_Pa <= sm.stress_high_Pa))


def test_the_data_a_of_R_is_the_exact_one(setting):
    _, _, cal, sm = setting
    me = sm.method
    # ln(a(R)/a) from the curves against the closed form, both relative to their means over the
    # calibrated range (the constant S/F_s is not known to the data)
    lo, hi = cal.stiffening_range
    R = np.geomspace(lo, hi, 200)
    ref_mean = float(np.mean(np.log(a_exact(R))))
    data = np.log(sm.a_local_Pa_per_pN / sm.a_Pa_per_pN)
    exact = np.log(a_exact(RATIOS)) - ref_mean
    err = np.interp(np.log(RATIOS), np.log(me.curve_ratio), me.curve_err)
    assert np.all(np.abs(data - exact) <= 3 * err + 0.01), (data, exact, err)
    # the law-level theory (--law), scaled over the calibrated range, is the closed form too
    assert np.allclose(np.log(sm.a_theory_Pa_per_pN / sm.a_Pa_per_pN), exact, atol=2e-3)


def test_regimes_from_the_data_and_from_the_theory(setting):
    *_, sm = setting
    # n = d ln sigma / d ln F = 1 + 1/R for this law: weak below R = 2, strong above R = 10
    n_exact = 1 + 1 / RATIOS
    assert np.all(np.abs(sm.method.exponent - n_exact) <= 0.06), sm.method.exponent
    assert list(sm.regime_theory) == ["weak", "weak", "weak", "crossover", "crossover", "strong"]
    clear = (np.abs(n_exact - 1.5) > 0.06) & (np.abs(n_exact - 1.1) > 0.045)    # R = 1.3, 1.5, 4, 20
    assert clear.sum() == 4 and list(sm.regime[clear]) == list(sm.regime_theory[clear]), sm.regime


def test_near_the_top_of_the_bulk_ramp_the_exponent_is_the_last_resolved_one():
    # ramps to R = 30: a one-sided window at R = 25 reads n = 1.18-1.23 (the spline's end; exact 1.04);
    # the last window inside the data is within 0.1 of it
    for seed in (1, 2, 3):
        ref, mac = curves(top=30.0, seed=seed)
        me = method_error([25 * K0], ref, calibrate(ref, mac, n_boot=0))
        assert abs(me.exponent[0] - 1.04) < 0.1, (seed, me.exponent)


def test_the_theory_route_is_the_closed_form():
    R = np.array([1.05, 1.3, 2.0, 5.0, 20.0, 100.0])
    a, n, a_inf = theory_local_factor("exponential", R)            # law units: S/F_s = 1
    assert np.allclose(a, np.sqrt((R - 1) / (R + 1)), rtol=1e-4)
    assert np.allclose(n, 1 + 1 / R, atol=5e-3)
    assert a_inf == pytest.approx(1.0, rel=1e-4)
    assert list(regime_of(1 + 1 / R)) == ["weak", "weak", "weak", "crossover", "strong", "strong"]
    a_c, n_c, _ = theory_local_factor("cubic", R)                   # odd law: F_eff = sigma exactly
    assert np.allclose(a_c, 1.0, rtol=1e-6) and np.allclose(n_c, 1.0, atol=1e-3)


def test_no_widening_where_a_of_R_is_flat():
    # the odd cubic f = x + x^3/3 has a(R) = S/F_s at every R: the total interval is the measurement part
    # up to the noise of the data's a(R), a few percent (at R <= 2.2 of the exponential law it adds > 30 %)
    top = 30.0
    y = np.concatenate([[0.0], np.geomspace(1e-4, 1.0, 400)]) * math.sqrt(top - 1)
    ref = reference_from_arrays(FS * (y + y ** 3 / 3), K0 * (1 + y ** 2))
    gamma = np.geomspace(1e-3, math.sqrt(top - 1), 120)
    stress = S * (gamma + gamma ** 3 / 3) * np.exp(0.01 * np.random.default_rng(3).standard_normal(gamma.size))
    cal = calibrate(ref, macro_modulus(gamma, stress), n_boot=50, rng=0)
    k = RATIOS * K0
    sm = infer_stress(np.arange(1.0, RATIOS.size + 1), k, 0.003 * k, ref, cal)
    widen = np.log(sm.stress_high_Pa / sm.stress_low_Pa) - np.log(sm.stress_meas_high_Pa / sm.stress_meas_low_Pa)
    assert np.all(sm.applies) and np.all(widen <= 0.05), widen
    assert set(sm.regime) == {"strong"}


def test_beyond_the_bulk_ramp_the_method_part_is_extrapolated_and_said():
    ref, mac = curves(top=30.0, macro_top=8.0)     # the bulk ramp stops at K/K0 = 8, the reference at 30
    cal = calibrate(ref, mac, n_boot=30, rng=0)
    k = np.array([4.0, 20.0]) * K0
    me = method_error(k, ref, cal, k_lin_err_pN_per_um=0.003 * k)
    assert list(me.extrapolated) == [False, True]
    assert me.ln_high[1] - me.ln_low[1] > 0 and "extrapolated" in me.message


def test_the_method_part_spans_the_ratios_the_k_lin_interval_reaches(setting):
    # k_lin measured 1.9 of its 5 % errors high at R = 1.5 (inside its 95 % interval): a(R) at the
    # measured R = 1.65 is 10 % above the truth's; the bias range over the reachable ratios covers it
    ref, _, cal, _ = setting
    k = np.array([1.5, 3.0]) * K0 * math.exp(1.9 * 0.05)
    sm = infer_stress([1.0, 2.0], k, 0.05 * k, ref, cal)
    sigma_in = S * (np.array([1.5, 3.0]) - 1)
    assert np.all((sm.stress_low_Pa <= sigma_in) & (sigma_in <= sm.stress_high_Pa)), (sm.stress_low_Pa, sigma_in)
    assert np.all(sm.method.ratio_low < [1.5, 3.0]) and np.all(sm.method.ratio_high > sm.ratio)


def test_below_the_data_the_lower_bound_follows_the_weak_regime(setting):
    # the data's a(R) cut to start at R = 1.5: a point at R = 1.2 lies below it; a ∝ F from there
    # (0.59 a(1.5) at R = 1.2, exact 0.67) keeps the input stress inside, a flat a(R) would not
    ref, _, cal, _ = setting
    keep = cal.local_ratio >= 1.5
    cut = replace(cal, local_ratio=cal.local_ratio[keep], local_ln_a=cal.local_ln_a[keep],
                  local_ln_force=cal.local_ln_force[keep], local_drift_sd=cal.local_drift_sd[keep])
    k = np.array([1.2]) * K0
    sm = infer_stress([1.0], k, 0.003 * k, ref, cut)
    assert sm.method_extrapolated[0]
    assert sm.stress_low_Pa[0] <= S * 0.2 <= sm.stress_high_Pa[0], (sm.stress_low_Pa, sm.stress_high_Pa)


def test_a_given_factor_has_a_method_error_only_with_a_law():
    ref, _ = curves()
    k = RATIOS * K0
    given = Calibration.given(2.0, 0.1)
    plain = infer_stress(np.arange(1.0, RATIOS.size + 1), k, 0.003 * k, ref, given)
    assert set(plain.regime) == {"unknown"} and plain.method.source == "none"
    assert np.allclose(plain.stress_low_Pa, plain.stress_meas_low_Pa)
    theory = infer_stress(np.arange(1.0, RATIOS.size + 1), k, 0.003 * k, ref, given, law="exponential")
    assert theory.method.source == "theory"
    # the given a is read as the strong-regime factor: the theory's a(R) = a sqrt((R-1)/(R+1)) below it
    sigma_in = S * (RATIOS - 1)
    assert np.all((theory.stress_low_Pa <= sigma_in) & (sigma_in <= theory.stress_high_Pa))
    assert np.allclose(theory.a_local_Pa_per_pN, 2.0 * np.sqrt((RATIOS - 1) / (RATIOS + 1)), rtol=1e-3)
    # a law whose strong limit is not 1 in its own units (wlc: 1/b = 2^(1/3)): the given a is that limit;
    # the generator's a(R) by bisection and the symbolic b are the independent route
    wlc = infer_stress(np.arange(1.0, RATIOS.size + 1), k, 0.003 * k, ref, given, law="wlc")
    exact = model_a(Law("wlc"), RATIOS, 1.0, 1.0) / strong_regime_a(Law("wlc"), 1.0, 1.0)
    assert np.allclose(wlc.a_local_Pa_per_pN, 2.0 * exact, rtol=1e-3)
