"""End to end on synthetic data with a known answer: traces + bulk ramp -> stress.

Each law runs at two QPD noise levels with 16 stressed locations per run (stiffening ratios
2..20, log-uniform), one beyond the reference and two unstressed controls, so coverage is
pooled over 32 applicable points per law. The truth is the exact-NSIM stress a_model·F_eff, a_model
the generator's exact a(R) (derived from its bulk and probe models, never from calibrate()) over the
calibrated range; the input stress itself, inside the total interval (with NSIM's method error), at every
applicable point; and where NSIM's constant-a assumption holds (|a(R)/a_model - 1| <= 2 %), inside the
measurement part alone (see ``nsim_theory.inference._coverage``). Cheaper than the documented measurement: one seed,
120 spline bins, 8 remote curves.
"""

from functools import lru_cache

import numpy as np
import pytest

from nsim_theory.inference._coverage import measure_coverage
from nsim_theory.inference._traces import lepski

NOISES = (0.002, 0.005)
FAST = dict(seeds=[0], points=16, synthetic_options={"n_remote": 8},
            trace_options={"n_bins": 120})


@lru_cache(maxsize=None)
def _coverage(law: str):
    return measure_coverage([law], NOISES, **FAST)


def _flag_mismatches(law: str, noise: float):
    return [(round(r.ratio[i], 2), r.flag[i]) for r in _coverage(law).runs if r.noise == noise
            for i in range(r.n_points) if (r.flag[i] == "ok") != r.applies_true[i]]


@pytest.mark.parametrize("law", ["exponential", "powerlaw_buckling", "cubic", "wlc"])
def test_coverage(law):
    # pooled over both noise levels; the documented 3-seed table (docs/inference.md) has >= 0.944 per cell
    res = _coverage(law)
    n_app = sum(c.n_applicable for c in res.cells)
    n_cov = sum(c.n_covered for c in res.cells)
    assert n_app >= 30, n_app
    assert all(c.n_calibration_failed == 0 for c in res.cells), res.table()
    assert n_cov / n_app >= 0.9, res.table()
    assert all(c.coverage >= 0.9 for c in res.cells), res.table()     # and per noise level


@pytest.mark.parametrize("law", ["exponential", "powerlaw_buckling", "cubic", "wlc"])
def test_the_total_intervals_cover_the_input_stress(law):
    # the acceptance criterion: the stress the generator put there, inside the total interval
    # (measurement and calibration, and NSIM's method error at each point's stiffening ratio)
    res = _coverage(law)
    assert all(c.coverage_total >= 0.9 for c in res.cells), res.table()
    assert all(res._passes(c) == (c.coverage_total >= 0.9 and c.coverage >= 0.9 and c.flags_agree)
               for c in res.cells)


@pytest.mark.parametrize("law", ["exponential", "powerlaw_buckling", "cubic", "wlc"])
def test_the_data_regime_is_the_theorys(law):
    # the regime read from the data's curves against the law-level theory's at the true stiffening ratio.
    # The exponential law's points lie close to the thresholds (n = 1 + 1/R: 1.1 at R = 10, 1.5 at R = 2)
    # and near the top of its bulk ramp, whose spline end biases n up by ~0.07 (docs/inference.md), so
    # misses there are neighbouring regimes with n off by less than 0.25; never weak for strong
    res = _coverage(law)
    n = sum(c.n_regime for c in res.cells)
    agree = sum(c.n_regime_agree for c in res.cells)
    assert n >= 25 and agree / n >= 0.6, res.table()
    for r in res.runs:
        for g, g_true, x, x_true in zip(r.regime, r.regime_true, r.exponent, r.exponent_true):
            if g_true:
                assert abs(x - x_true) <= 0.25 and {g, g_true} != {"weak", "strong"}, (r.noise, g, g_true, x, x_true)


@pytest.mark.parametrize("law", ["exponential", "powerlaw_buckling", "cubic", "wlc"])
def test_coverage_of_the_input_stress_where_nsim_assumptions_hold(law):
    res = _coverage(law)
    n = sum(c.n_assumption for c in res.cells)
    covered = sum(c.n_covered_assumption for c in res.cells)
    assert n >= 4, res.table()                     # the measurement has points to judge
    assert covered / n >= 0.9, res.table()


def test_the_generator_a_is_derived_not_calibrated():
    import math

    from nsim_theory import Law
    from nsim_theory.inference._synthetic import model_a, strong_regime_a
    R = np.array([1.5, 2.0, 20.0, 1e4])
    # exp(50x) - 1: S(k) = k/50 - 1, S~(k) = sqrt(k^2 - 50^2)/50, so a = (S/F_s) sqrt((R-1)/(R+1))
    assert np.allclose(model_a(Law("exponential"), R, 5.0, 10.0), 2 * np.sqrt((R - 1) / (R + 1)), rtol=1e-12)
    assert np.allclose(model_a(Law("cubic"), R, 5.0, 10.0), 2.0, rtol=1e-12)       # odd: S = S~
    # lim a = (S/F_s)/b, b = q^(1-alpha): wlc q = 1/2, alpha = 2/3
    assert strong_regime_a(Law("wlc"), 5.0, 10.0) == pytest.approx(2 / 0.5 ** (1 / 3), rel=1e-12)
    assert model_a(Law("wlc"), [1e9], 5.0, 10.0)[0] == pytest.approx(2 / 0.5 ** (1 / 3), rel=1e-3)
    assert math.isclose(model_a(Law("powerlaw_buckling"), [1e9], 5.0, 10.0)[0], 2 / math.sqrt(2), rel_tol=1e-3)


def test_lepski_outlier_window_is_a_false_alarm():
    # a plateau at 1.0 whose first (noisiest) window is 2.2 errors off (the 2nd +0.5): the all-pairs rule
    # stops at the 2nd window and the drift from the outlier makes the error ~0.16; the gross-failure check
    # leaves the outlier out and reaches the plateau (such points were flagged beyond_reference)
    w = list(np.geomspace(0.03, 1.0, 14))
    e = [0.07 * (w[0] / x) ** 1.5 for x in w]
    v = [1.0 + 0.1 * ((-1) ** i) * e[i] for i in range(14)]
    v[0], v[1] = 1.0 + 2.2 * e[0], 1.0 + 0.5 * e[1]
    ests = list(zip(v, e, w))
    b0, eb0, w0 = lepski(ests, max_outliers=0)
    b1, eb1, w1 = lepski(ests, max_outliers=1)
    assert w0 == w[1] and eb0 > 0.1
    assert w1 == w[-1] and abs(b1 - 1.0) <= 2 * eb1 and eb1 < 0.01


def test_lepski_keeps_a_bias_driven_stop():
    # a real bias ~ w^6 stops the rule where it shows; leaving one window out must not move the stop
    w = np.geomspace(0.03, 1.0, 14)
    e = 0.02 * (w[0] / w) ** 1.5
    v = 1.0 + 0.5 * w ** 6
    ests = list(zip(v, e, w))
    assert lepski(ests, max_outliers=1) == lepski(ests, max_outliers=0)
    assert lepski(ests)[2] < w[-1]


_WIDE = ("known: some intervals are wider than a factor 4 at this cheap setting (8 remote curves): "
         "cubic at 0.5 % all points at 10.7x, where the pooled k0 of 8 curves has a large error (order-3 "
         "drift term) and the calibration bootstrap turns it into a 60 % error of a")


@pytest.mark.parametrize("law", [
    "exponential", "powerlaw_buckling",
    pytest.param("cubic", marks=pytest.mark.xfail(strict=True, reason=_WIDE)), "wlc"])
def test_intervals_informative(law):
    for r in _coverage(law).runs:          # narrower than a factor 2 either way, total and measurement part
        for lo, hi, mlo, mhi, f in zip(r.stress_low_Pa, r.stress_high_Pa, r.stress_meas_low_Pa,
                                       r.stress_meas_high_Pa, r.flag):
            if f == "ok":
                assert hi / lo < 4.0 and lo <= mlo < mhi <= hi, (r.noise, lo, hi, mlo, mhi)


_K_LIN_TAIL = ("known: at 0.5 % noise one cubic point at k_lin = 2.19 k0 is flagged below_k0 although "
               "NSIM applies, and the point at 100 k0 is flagged below_k0 instead of beyond_reference (the "
               "k0 of 8 remote curves has a large error at this setting, a 60 % error of a)")


@pytest.mark.parametrize("law, noise", [
    ("exponential", 0.002), ("exponential", 0.005), ("powerlaw_buckling", 0.002),
    ("powerlaw_buckling", 0.005),
    ("cubic", 0.002),
    pytest.param("cubic", 0.005, marks=pytest.mark.xfail(strict=True, reason=_K_LIN_TAIL)),
    ("wlc", 0.002), ("wlc", 0.005)])
def test_flags_exactly_where_nsim_does_not_apply(law, noise):
    assert not _flag_mismatches(law, noise)
    for r in (r for r in _coverage(law).runs if r.noise == noise):   # beyond-reference point, 2 controls
        assert r.flag[-3] == "beyond_reference" and set(r.flag[-2:]) <= {"below_k0", "no_k_lin"}, r.flag


def test_a_recovered_within_error():
    # cubic: k_nl(F) and K(sigma) have the same shape, so a is exactly S/F_s = 2 Pa/pN
    for r in _coverage("cubic").runs:
        assert abs(r.a_Pa_per_pN - 2.0) <= 2 * r.a_err_Pa_per_pN, (r.noise, r.a_Pa_per_pN, r.a_err_Pa_per_pN)
        assert abs(r.a_exact_Pa_per_pN - 2.0) < 1e-9              # derived, not calibrated
