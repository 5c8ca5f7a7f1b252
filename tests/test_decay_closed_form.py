"""The decay fit against closed forms: ordinary least squares written out on synthetic power laws.

:func:`nsim_theory.inference.fit_decay` fits ln σ = ln A − p ln r. Here the slope, intercept and
standard error come from the textbook sums (``math.fsum``, no numpy or scipy), the t quantile
from the Student t distribution's CDF written with mpmath's incomplete beta function, and the
data from power laws whose exponent is known: exact (the fit returns p and A to rounding) and
with log-normal noise (the fit returns the closed-form slope of those same points).
"""

from __future__ import annotations

import math
from fractions import Fraction

import mpmath
import numpy as np
import pytest

from nsim_theory.errors import DataError
from nsim_theory.inference import fit_decay


def _ols(r, stress) -> tuple[float, float, float]:
    """``(p, A, stderr of p)`` of ln stress = ln A − p ln r: the closed-form least-squares sums."""
    x = [math.log(v) for v in r]
    y = [math.log(v) for v in stress]
    n = len(x)
    xm, ym = math.fsum(x) / n, math.fsum(y) / n
    sxx = math.fsum((a - xm) ** 2 for a in x)
    slope = math.fsum((a - xm) * (b - ym) for a, b in zip(x, y)) / sxx
    intercept = ym - slope * xm
    rss = math.fsum((b - intercept - slope * a) ** 2 for a, b in zip(x, y))
    return -slope, math.exp(intercept), math.sqrt(rss / (n - 2) / sxx)


def _t_quantile(q: float, dof: int) -> float:
    """The q-quantile (q > 1/2) of Student's t: F(t) = 1 − I_{dof/(dof+t²)}(dof/2, 1/2)/2 solved for t."""
    with mpmath.workdps(30):
        cdf = lambda t: 1 - mpmath.betainc(dof / 2, 0.5, 0, dof / (dof + t * t), regularized=True) / 2
        return float(mpmath.findroot(lambda t: cdf(t) - q, (mpmath.mpf(0), mpmath.mpf(60)), solver="illinois"))


@pytest.mark.parametrize("p, amplitude, r", [
    (2.0, 100.0, np.geomspace(3.0, 30.0, 12)),
    (3.0, 7.5, np.geomspace(1.0, 50.0, 7)),
    (1.669, 1e-3, np.array([2.0, 2.5, 4.0, 9.0, 9.5, 20.0])),
    (0.5, 1e6, np.linspace(1.0, 100.0, 30)),
])
def test_an_exact_power_law_gives_its_exponent_and_prefactor(p, amplitude, r):
    fit = fit_decay(r, amplitude * r ** -p, n_boot=0)
    assert fit.success and fit.status == "ok" and fit.ci_method == "t"
    assert fit.decay_exponent == pytest.approx(p, rel=1e-12)
    assert fit.prefactor == pytest.approx(amplitude, rel=1e-10)
    # scipy's standard error goes through 1 - r^2, so on exact data it is ~1e-8, not ~1e-16
    assert fit.stderr < 1e-7 and fit.ci_t[0] <= fit.decay_exponent <= fit.ci_t[1]
    assert fit.ci_t[1] - fit.ci_t[0] < 1e-6


def test_an_exact_power_law_with_a_bootstrap_gives_its_exponent():
    r = np.linspace(1.0, 100.0, 30)
    fit = fit_decay(r, 1e6 * r ** -0.5, n_boot=200)
    assert fit.success and fit.decay_exponent == pytest.approx(0.5, rel=1e-12)
    # both widths are at rounding level: the bootstrap's interval is kept, and it is the point
    assert fit.ci_method == "bootstrap" and fit.ci[1] - fit.ci[0] < 1e-12
    assert fit.ci[0] == pytest.approx(0.5, rel=1e-12) and fit.ci[1] == pytest.approx(0.5, rel=1e-12)


@pytest.mark.parametrize("seed, p, n, noise", [(0, 2.0, 12, 0.05), (1, 2.86, 8, 0.2), (2, 1.65, 40, 0.1)])
def test_a_noisy_power_law_gives_the_closed_form_least_squares_fit(seed, p, n, noise):
    gen = np.random.default_rng(seed)
    r = np.sort(gen.uniform(2.0, 40.0, n))
    stress = 50.0 * r ** -p * np.exp(noise * gen.standard_normal(n))
    fit = fit_decay(r, stress, n_boot=500, rng=seed)
    p_ols, a_ols, se = _ols(r, stress)
    assert fit.decay_exponent == pytest.approx(p_ols, rel=1e-12)
    assert fit.prefactor == pytest.approx(a_ols, rel=1e-10)
    assert fit.stderr == pytest.approx(se, rel=1e-10)
    half = _t_quantile(0.975, n - 2) * se
    assert fit.ci_t == pytest.approx((p_ols - half, p_ols + half), rel=1e-10)
    # the fit is not the truth: the noise moves it by about its standard error
    assert abs(fit.decay_exponent - p) < 4 * se and fit.decay_exponent != pytest.approx(p, rel=1e-6)


def test_the_bootstrap_interval_of_homoscedastic_noise_is_about_the_t_interval():
    """With equal errors on 40 points the percentile bootstrap of pairs and the t-interval
    estimate the same spread of the slope: they agree to within a third."""
    gen = np.random.default_rng(5)
    r = np.geomspace(2.0, 40.0, 40)
    stress = 10.0 * r ** -2.3 * np.exp(0.1 * gen.standard_normal(r.size))
    fit = fit_decay(r, stress, n_boot=4000, rng=7)
    p_ols, _, se = _ols(r, stress)
    assert fit.ci_method == "bootstrap" and fit.n_boot_used == 4000
    lo, hi = fit.ci
    assert lo < p_ols < hi
    assert (hi - lo) / (2 * _t_quantile(0.975, r.size - 2) * se) == pytest.approx(1.0, abs=1 / 3)


def test_the_t_quantile_written_out_matches_known_values():
    """The closed form above against tabulated quantiles (t_{0.975} for 1, 10 and 30 degrees)."""
    assert _t_quantile(0.975, 1) == pytest.approx(12.7062047, rel=1e-7)
    assert _t_quantile(0.975, 10) == pytest.approx(2.2281389, rel=1e-7)
    assert _t_quantile(0.975, 30) == pytest.approx(2.0422725, rel=1e-7)


# ------------------------------------------------------------------ what the fit refuses and records
def _noisy(n: int = 12, p: float = 1.669, noise: float = 0.05, seed: int = 11):
    gen = np.random.default_rng(seed)
    r = np.geomspace(2.0, 40.0, n)
    return r, 50.0 * r ** -p * np.exp(noise * gen.standard_normal(n))


@pytest.mark.parametrize("bad, row, count", [
    ({"r": (2, 0.0)}, 3, 1), ({"r": (0, -1.0)}, 1, 1), ({"r": (0, math.inf)}, 1, 1),
    ({"s": (1, 0.0)}, 2, 1), ({"s": (5, -2.0)}, 6, 1), ({"s": (4, math.nan), "r": (6, 0.0)}, 5, 2),
])
def test_a_point_where_nsim_does_not_apply_is_a_data_error_naming_its_row(bad, row, count):
    r, s = _noisy()
    for which, (i, value) in bad.items():
        (r if which == "r" else s)[i] = value
    with pytest.raises(DataError) as info:
        fit_decay(r, s, n_boot=10)
    assert info.value.row == row
    assert f"{count} point(s) with r <= 0, stress <= 0 or NaN; fit only points where NSIM applies" in str(info.value)


def test_arrays_of_other_shapes_are_a_data_error():
    r, s = _noisy()
    for rr, ss in ((r, s[:-1]), (r.reshape(3, 4), s.reshape(3, 4))):
        with pytest.raises(DataError, match="^r_um and stress must be 1-D arrays of equal length$"):
            fit_decay(rr, ss)
    for e in (np.full(11, 0.1), np.r_[np.full(11, 0.1), math.nan], np.r_[np.full(11, 0.1), -0.1]):
        with pytest.raises(DataError, match="^log_err must be finite, >= 0, one per point$"):
            fit_decay(r, s, log_err=e)
    assert fit_decay(r, s, log_err=np.zeros(12), n_boot=10).success


@pytest.mark.parametrize("r, distinct", [([2.0, 5.0], 2), ([2.0, 2.0, 5.0, 5.0], 2), ([3.0, 3.0, 3.0], 1)])
def test_fewer_than_three_distinct_radii_give_no_fit(r, distinct):
    fit = fit_decay(r, [1.0 / v for v in r])
    assert fit.success is False and fit.status == "too_few_points" and fit.n_points == len(r)
    assert fit.message == f"{len(r)} points ({distinct} distinct r); a decay fit with an interval needs at least 3"
    assert fit_decay([2.0, 3.0, 5.0], [0.5, 0.3, 0.25], n_boot=10).success


def test_the_fit_records_what_it_was_given():
    r, s = _noisy()
    fit = fit_decay(r, s)
    assert (fit.n_points, fit.n_boot, fit.confidence, fit.r_range_um) == (12, 4000, 0.95, (2.0, 40.0))
    assert fit.ci_method == "bootstrap" and fit.bootstrap_note == "" and fit.ci == fit.ci_bootstrap
    p, (lo, hi), (t0, t1) = fit.decay_exponent, fit.ci, fit.ci_t
    assert fit.message == (f"p = {p:.3f}, 95% bootstrap CI [{lo:.3f}, {hi:.3f}], "
                           f"t-interval [{t0:.3f}, {t1:.3f}] from 12 points")
    at90 = fit_decay(r, s, confidence=0.9, n_boot=500)
    assert at90.confidence == 0.9 and at90.ci_t == pytest.approx(
        (p - _t_quantile(0.95, 10) * at90.stderr, p + _t_quantile(0.95, 10) * at90.stderr), rel=1e-10)


def test_randomness_only_through_rng():
    r, s = _noisy()
    default, again = fit_decay(r, s, n_boot=300), fit_decay(r, s, n_boot=300)
    assert default.ci_bootstrap == again.ci_bootstrap == fit_decay(r, s, n_boot=300, rng=0).ci_bootstrap
    assert default.ci_bootstrap != fit_decay(r, s, n_boot=300, rng=1).ci_bootstrap
    assert fit_decay(r, s, n_boot=300, rng=np.random.default_rng(3)).ci_bootstrap == \
        fit_decay(r, s, n_boot=300, rng=3).ci_bootstrap


def test_inputs_may_be_exact_rationals():
    """Numbers float() reads, as a table of exact values gives them: the fit of their floats."""
    r, s = _noisy()
    e = np.full(12, 0.05)
    exact = fit_decay([Fraction(v) for v in r], [Fraction(v) for v in s], log_err=[Fraction(v) for v in e],
                      n_boot=200)
    assert exact.ci_bootstrap == fit_decay(r, s, log_err=e, n_boot=200).ci_bootstrap


# ------------------------------------------------------------------ the bootstrap, against counts and a simulation
def test_replicates_with_fewer_than_three_distinct_radii_are_discarded_at_the_rate_of_counting():
    """On 3 distinct radii a replicate holds all three with probability 3!/3^3 = 2/9; the others
    are discarded, and with 2/9 < 0.9 usable the t-interval is reported."""
    r = np.array([2.0, 5.0, 11.0])
    fit = fit_decay(r, [0.26, 0.038, 0.0083], n_boot=9000)
    assert abs(fit.n_boot_used - 2000) < 4 * math.sqrt(9000 * 2 / 9 * 7 / 9)
    assert fit.ci_method == "t" and fit.ci == fit.ci_t
    assert fit.bootstrap_note == f"only {fit.n_boot_used} of 9000 replicates usable"
    p, (t0, t1) = fit.decay_exponent, fit.ci_t
    assert fit.message == (f"p = {p:.3f}, 95% t-interval [{t0:.3f}, {t1:.3f}] from 3 points "
                           f"(bootstrap unstable: {fit.bootstrap_note})")


@pytest.mark.parametrize("seed, used, method", [(5, 9, "bootstrap"), (3, 8, "t")])
def test_the_bootstrap_is_kept_with_90_percent_of_its_replicates_usable(seed, used, method):
    """On 5 distinct radii a replicate holds at least three with probability 1 - 305/3125; of 10
    replicates these seeds draw 9 and 8 usable."""
    fit = fit_decay([2.0, 3.0, 5.0, 8.0, 13.0], [0.26, 0.11, 0.041, 0.016, 0.0062], n_boot=10, rng=seed)
    assert fit.n_boot_used == used and fit.ci_method == method


def test_radii_spread_over_a_tiny_range_are_distinct_relative_to_their_spread():
    r = 1.0 + 1e-9 * np.arange(10)
    gen = np.random.default_rng(2)
    fit = fit_decay(r, 3.0 * np.exp(1e-9 * gen.standard_normal(10)), n_boot=500)
    assert fit.n_boot_used == 500


def test_the_bootstrap_of_stated_errors_matches_a_simulation_of_its_own():
    """An exact power law with one stated error e per ln sigma: each replicate's slope is the
    resampled points' least-squares slope with N(0, e) added to each ln sigma. The fit's 95 %
    percentile interval against the quantiles of 200,000 such replicates drawn here (their
    quantiles hold to 0.5 %; the fit's 20,000 to about 2 %)."""
    r = np.geomspace(2.0, 40.0, 40)
    e = 0.05
    fit = fit_decay(r, 10.0 * r ** -2.3, log_err=np.full(r.size, e), n_boot=20000, rng=4)
    gen = np.random.default_rng(12345)
    x = np.log(r)
    slopes = []
    for _ in range(10):
        xb = x[gen.integers(0, r.size, (20000, r.size))]
        yb = -2.3 * xb + e * gen.standard_normal(xb.shape)
        xc = xb - xb.mean(axis=1, keepdims=True)
        slopes.append(-np.sum(xc * yb, axis=1) / np.sum(xc * xc, axis=1))
    lo, hi = np.quantile(np.concatenate(slopes), [0.025, 0.975])
    assert fit.ci_method == "bootstrap"
    assert fit.ci == pytest.approx((lo, hi), abs=0.03 * (hi - lo))
    assert fit.ci[1] - fit.ci[0] == pytest.approx(hi - lo, rel=0.04)


def _width_allowed(r, s, log_err) -> float:
    """The widest interval the data allow, written out: 2 t se of the wider of the OLS error and
    the OLS error with each point's stated error (capped at the spread of ln sigma) propagated."""
    x = [math.log(v) for v in r]
    y = [math.log(v) for v in s]
    n = len(x)
    xm, ym = math.fsum(x) / n, math.fsum(y) / n
    sxx = math.fsum((a - xm) ** 2 for a in x)
    spread = math.sqrt(math.fsum((b - ym) ** 2 for b in y) / n)
    _, _, se = _ols(r, s)
    stated = math.sqrt(se ** 2 + math.fsum((a - xm) ** 2 * min(e, spread) ** 2 for a, e in zip(x, log_err)) / sxx ** 2)
    return 2 * _t_quantile(0.975, n - 2) * max(se, stated)


@pytest.mark.parametrize("scale, accepted", [(2.0, True), (3.0, False), (176.0, False)])
def test_a_bootstrap_wider_than_the_data_allow_gives_way_to_the_t_interval(scale, accepted):
    """One point with a large stated error: the bootstrap interval is kept while it is at most
    twice the width the data allow (closed form above), else the note gives the ratio."""
    r, s = _noisy()
    e = np.full(12, 0.01)
    e[3] = scale
    lo, hi = fit_decay(r, s, log_err=e, max_width_ratio=1e9).ci_bootstrap
    ratio = (hi - lo) / _width_allowed(r, s, e)
    assert (ratio <= 2) == accepted and (1.5 < ratio < 3 or scale == 176.0)
    fit = fit_decay(r, s, log_err=e)
    assert fit.ci_method == ("bootstrap" if accepted else "t")
    if not accepted:
        assert fit.bootstrap_note == (f"its interval [{lo:.3f}, {hi:.3f}] is {ratio:.3g} times as wide as the "
                                      "scatter and the points' errors allow (limit 2)")


def test_a_bootstrap_interval_that_misses_the_fit_gives_way_to_the_t_interval():
    r, s = _noisy()
    fit = fit_decay(r, s, n_boot=2, rng=0)
    lo, hi = fit.ci_bootstrap
    assert not lo <= fit.decay_exponent <= hi
    assert fit.ci_method == "t" and fit.bootstrap_note == f"its interval [{lo:.3f}, {hi:.3f}] misses the fitted p"


def test_no_replicates_asked_for():
    r, s = _noisy()
    assert fit_decay(r, s, n_boot=0).bootstrap_note == "no bootstrap replicates asked for"
    assert fit_decay(r, s, n_boot=1).bootstrap_note != "no bootstrap replicates asked for"
