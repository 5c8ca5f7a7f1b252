"""End to end on synthetic data with a known answer: traces + bulk ramp -> stress (issue 4's criterion).

Each law runs at two QPD noise levels with 16 stressed locations per run (stiffening ratios
2..20, log-uniform), one beyond the reference and two unstressed controls, so coverage is
pooled over 32 applicable points per law. The truth is the exact-NSIM stress a_exact·F_eff
(see ``nsim_theory.inference._coverage``). Cheaper than the documented measurement: one seed,
120 spline bins, 8 remote curves.
"""

from functools import lru_cache

import pytest

from nsim_theory.inference._coverage import measure_coverage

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


_WIDE = ("known: some intervals are wider than a factor 4 at this cheap setting (8 remote curves): "
         "powerlaw_buckling at 0.5 % noise 10.6x and 73.5x (k_lin tail), cubic 5.8x at 0.2 % and a "
         "lower bound of 0 at 0.5 %, where the pooled k0 of 8 curves has a large error (order-3 "
         "drift term) and the calibration bootstrap turns it into a 60 % error of a")


@pytest.mark.parametrize("law", [
    "exponential", pytest.param("powerlaw_buckling", marks=pytest.mark.xfail(strict=True, reason=_WIDE)),
    pytest.param("cubic", marks=pytest.mark.xfail(strict=True, reason=_WIDE)), "wlc"])
def test_intervals_informative(law):
    for r in _coverage(law).runs:          # narrower than a factor 2 either way
        for lo, hi, f in zip(r.stress_low_Pa, r.stress_high_Pa, r.flag):
            if f == "ok":
                assert hi / lo < 4.0, (r.noise, lo, hi)


_K_LIN_TAIL = ("known: at 0.5 % noise one cubic point at k_lin = 2.2 k0 is flagged below_k0 although "
               "NSIM applies, and the point at 100 k0 is flagged below_k0 instead of beyond_reference (the "
               "k0 of 8 remote curves has a large error at this setting)")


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
        assert abs(r.a_exact_Pa_per_pN - 2.0) < 0.02
