"""End to end on synthetic data with a known answer: traces + bulk ramp -> stress."""

import numpy as np
import pytest
from scipy.optimize import brentq

from nsim_theory import Law
from nsim_theory.inference import (calibrate, combine_remote, infer_stress, macro_modulus, make_synthetic,
                                   process_traces)

LAWS = [Law("exponential", mu=50), Law("powerlaw_buckling", n=3, fb=1), Law("cubic")]
R = np.array([3.0, 4.0, 5.5, 7.5, 10.0, 2.0, 6.0, 12.0])


def _field(law):
    """Stresses giving k_lin = 12, 8, 5, 3, 2 k0 (well inside the reference), one at 100 k0
    (beyond it: the remote drags stop at k_nl = 30 k0) and two unstressed controls."""
    ratios = np.array([12.0, 8.0, 5.0, 3.0, 2.0, 100.0])
    x0 = np.array([brentq(lambda x: law.np.df(x) - q * law.k0, 0.0, 0.999 * min(law.domain[1], 50.0))
                   for q in ratios])
    return np.concatenate([10.0 * law.np.f(x0), [0.0, 0.0]])   # stress_scale_Pa = 10


def _run(law, noise, seed=0):
    SIG = _field(law)
    d = make_synthetic(law, R, SIG, noise=noise, rng=seed, n_remote=10, stress_scale_Pa=10.0)
    res = process_traces(d.traces, d.setups)
    ref = combine_remote([v for k, v in res.items() if k.startswith("remote")])
    cal = calibrate(ref, macro_modulus(d.macro["strain"], d.macro["stress_Pa"]))
    cells = [res[f"cell_{i + 1:02d}"] for i in range(R.size)]
    sm = infer_stress(R, [c.k_lin_pN_per_um for c in cells], [c.k_lin_err_pN_per_um for c in cells], ref, cal)
    return d, cal, sm, SIG


@pytest.mark.parametrize("noise", [0.002, 0.005])
@pytest.mark.parametrize("law", LAWS, ids=lambda l: l.name)
def test_recovers_stress_and_flags(law, noise):
    d, cal, sm, SIG = _run(law, noise)
    assert cal.success, cal.message
    truth = d.truth
    # flagged exactly where NSIM does not apply (no stress, or beyond the reference)
    assert np.array_equal(sm.applies, truth["applies_true"]), (sm.flag, truth["applies_true"])
    assert not truth["applies_true"][SIG == 0].any() and not truth["applies_true"][5]
    assert set(sm.flag[SIG == 0]) <= {"below_k0", "no_k_lin"}   # no_k_lin: initial slope unresolved
    assert sm.flag[5] == "beyond_reference"
    ok = sm.applies
    s_true = truth["stress_nsim_exact_Pa"][ok]
    inside = (sm.stress_low_Pa[ok] <= s_true) & (s_true <= sm.stress_high_Pa[ok])
    assert inside.mean() >= 0.9, (inside, sm.stress_low_Pa[ok], s_true, sm.stress_high_Pa[ok])
    # intervals are informative, not vacuous: narrower than a factor 2 either way
    assert np.all(sm.stress_high_Pa[ok] / sm.stress_low_Pa[ok] < 4.0)


def test_a_recovered_within_error():
    d, cal, _, _ = _run(Law("cubic"), 0.002)
    # cubic: k_nl(F) and K(sigma) have the same shape, so a is exactly S/F_s = 2 Pa/pN
    assert abs(cal.a_Pa_per_pN - 2.0) <= 2 * cal.a_err_Pa_per_pN + 1e-12
    assert abs(d.a_asymptotic_Pa_per_pN - 2.0) < 1e-6


@pytest.mark.xfail(strict=True, reason="known: for the worm-like chain the calibration on noisy data "
                   "picks a different shared power-law range than on exact curves, so the stress "
                   "intervals miss the exact-data NSIM stress (coverage 0.4 at seed 0)")
def test_recovers_stress_wlc():
    test_recovers_stress_and_flags(Law("wlc"), 0.002)
