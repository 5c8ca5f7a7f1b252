"""Intervals that cannot break: no zero lower bound on a log-scale stress, a bootstrap that falls back
to the t-interval where it is unstable, and verdicts that never hold two exponents the data resolve."""

from __future__ import annotations

import numpy as np

from nsim_theory.inference import Calibration, fit_decay, infer_stress, reference_from_arrays


def _broken_case():
    # what the run fed the decay fit: 12 stresses with p = 1.669, one of them with an
    # interval that reached 0, whose log error became ln(high / 1e-300) / (2 * 1.96) ~ 176
    r = np.geomspace(3.0, 30.0, 12)
    gen = np.random.default_rng(7)
    s = 100.0 * (r / 3.0) ** -1.669 * np.exp(0.03 * gen.standard_normal(r.size))
    lerr = np.full(r.size, 0.05)
    lerr[4] = np.log(2.0 * s[4] / 1e-300) / (2 * 1.959964)
    return r, s, lerr


def test_a_broken_bootstrap_falls_back_to_the_t_interval():
    r, s, lerr = _broken_case()
    d = fit_decay(r, s, log_err=lerr, n_boot=4000, rng=0)
    lo_b, hi_b = d.ci_bootstrap
    assert hi_b - lo_b > 20                               # the percentile interval is broken, as in the issue
    assert d.ci_method == "t" and d.ci == d.ci_t and "bootstrap unstable" in d.message, d.message
    assert d.ci_t[0] < 1.669 < d.ci_t[1] and d.ci_t[1] - d.ci_t[0] < 0.3
    assert not (d.consistent_with(2.0) and d.consistent_with(3.0))
    assert not d.consistent_with(2.0) and not d.consistent_with(3.0)


def test_a_stable_bootstrap_is_kept():
    r, s, lerr = _broken_case()
    lerr[4] = 0.05
    d = fit_decay(r, s, log_err=lerr, n_boot=4000, rng=0)
    assert d.ci_method == "bootstrap" and d.bootstrap_note == "" and d.ci == d.ci_bootstrap
    assert d.ci[0] < d.decay_exponent < d.ci[1]


def test_verdicts_never_hold_two_exponents_the_data_resolve():
    gen = np.random.default_rng(11)
    seen = 0
    for trial in range(200):
        n = int(gen.integers(4, 13))
        r = np.geomspace(3.0, 30.0, n)
        p = gen.uniform(1.5, 3.5)
        s = (r / 3.0) ** -p * np.exp(gen.uniform(0.02, 0.4) * gen.standard_normal(n))
        lerr = np.abs(gen.standard_normal(n)) * gen.choice([0.01, 0.3, 100.0])
        d = fit_decay(r, s, log_err=lerr, n_boot=400, rng=trial)
        resolved = not (d.ci_t[0] <= 2.0 <= d.ci_t[1] and d.ci_t[0] <= 3.0 <= d.ci_t[1])
        if resolved:
            seen += 1
            assert not (d.consistent_with(2.0) and d.consistent_with(3.0)), (trial, d.ci, d.ci_t)
        assert d.ci[0] <= d.decay_exponent <= d.ci[1], (trial, d.ci)
    assert seen > 50


def test_no_ok_point_has_a_zero_lower_stress():
    # k_lin 2 % above k0: its interval, with the reference's 2 % systematic, reaches the curve's start
    F = np.linspace(0.0, 100.0, 200)
    ref = reference_from_arrays(F, 10.0 * (1.0 + F / 10.0))
    cal = Calibration.given(2.0, 0.0)
    m = infer_stress([3.0, 6.0], [10.2, 30.0], [0.01, 0.3], ref, cal)
    assert list(m.flag) == ["below_k0", "ok"], m.flag
    ok = m.flag == "ok"
    assert np.all(m.stress_low_Pa[ok] > 0) and np.all(m.stress_low_Pa[ok] < m.stress_Pa[ok])
    assert np.isnan(m.stress_low_Pa[0]) and np.isnan(m.stress_Pa[0])
