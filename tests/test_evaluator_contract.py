"""What :func:`nsim_theory.numeric.evaluate` promises besides its values: the points it refuses
and how, the shape and fields of its result, its routes, and its error estimates, each against
an independent answer (the exact route, a closed form, or the definition of the field)."""

from __future__ import annotations

import math
import warnings
from fractions import Fraction

import numpy as np
import pytest

from nsim_theory import DomainError, Law, NotInvertibleError
from nsim_theory.exact import feff_exact
from nsim_theory.numeric import (BEYOND_RANGE, CLOSED, LOW_ACCURACY, NEGATIVE, NONE, NOT_A_NUMBER, OK, OVERFLOW,
                                 ROOT, SERIES, TARGET_RTOL, ZERO, evaluate, prepare)

#: k_nl - k0 starts with -x here (the compression branch x/(1 - x) softens the odd part): no weak series
NO_SERIES = "Piecewise((x + x**3, x >= 0), (x/(1 - x), True))"


def test_sigma_zero_is_exact():
    res = evaluate("cubic", [0.0, 1.0], estimate_error=True)
    assert (res.feff[0], res.x_eff[0], res.k_lin[0], res.error_estimate[0]) == (0.0, 0.0, 1.0, 0.0)
    assert res.route[0] == ZERO and res.status[0] == OK


def test_invalid_points_are_nan_with_an_infinite_error_and_no_route():
    """exponential has a closed form: an invalid point must not be handed to it."""
    assert prepare("exponential").closed is not None
    res = evaluate("exponential", [-1.0, 1.0, math.nan], errors="flag", estimate_error=True)
    assert list(res.status) == [NEGATIVE, OK, NOT_A_NUMBER] and list(res.route) == [NONE, CLOSED, NONE]
    assert np.isnan(res.feff[[0, 2]]).all() and np.isnan(res.x_eff[[0, 2]]).all() and np.isnan(res.k_lin[[0, 2]]).all()
    assert list(res.error_estimate[[0, 2]]) == [math.inf, math.inf]
    assert res.feff[1] == pytest.approx(float(feff_exact("exponential", 1, 20).feff), rel=TARGET_RTOL)


def test_an_infinite_stress_is_beyond_a_finite_sup_f_and_an_overflow_under_an_infinite_one():
    bounded = Law("x + x**3", domain=(-10, 1))
    assert bounded.sigma_max == 2.0
    assert list(evaluate(bounded, [math.inf, 1.0], errors="flag").status) == [BEYOND_RANGE, OK]
    assert list(evaluate("cubic", [math.inf], errors="flag").status) == [OVERFLOW]


def test_the_first_invalid_point_raises_and_counts_the_others():
    with pytest.raises(DomainError) as info:
        evaluate("cubic", [-1.0, -2.0, 1.0, math.nan])
    assert str(info.value) == ("cubic: sigma = -1 (index 0): sigma < 0: NSIM infers tensile stress only "
                               "(2 more invalid point(s); pass errors='flag' to get them flagged)")
    with pytest.raises(DomainError) as info:
        evaluate("cubic", [-1.0, 1.0])
    assert str(info.value).endswith("NSIM infers tensile stress only")


def test_bad_arguments_name_what_is_allowed():
    with pytest.raises(ValueError, match=r"^method must be one of auto, series, closed, root; got 'fast'$"):
        evaluate("cubic", [1.0], method="fast")
    with pytest.raises(NotInvertibleError) as info:
        evaluate(NO_SERIES, [1e-3], method="series")
    assert str(info.value).endswith(": no weak-regime series (f is not analytic at 0, or k_lin - k0 / k_nl - k0 "
                                    "does not start with a positive term)")
    with pytest.raises(NotInvertibleError) as info:
        evaluate("wlc", [1.0], method="closed")
    assert str(info.value) == ("wlc: no closed form of F_eff was found (or none that survives its float64 "
                               "check); use method='root'")


def test_the_result_keeps_the_shape_of_sigma_and_says_what_it_is():
    sigma = np.array([[1e-6, 0.5], [3.0, 40.0]])
    res = evaluate("wlc", sigma, estimate_error=True)
    for field in (res.sigma, res.feff, res.k_lin, res.x_eff, res.status, res.route, res.error_estimate):
        assert field.shape == (2, 2)
    assert res.route.dtype == np.int8 and res.status.dtype == np.int8
    assert res.law_name == Law("wlc").name and res.method == "auto"
    assert res.notes == tuple(prepare("wlc").notes)
    flat = evaluate("wlc", sigma.ravel())
    assert np.array_equal(res.feff.ravel(), flat.feff) and evaluate("wlc", [1.0]).error_estimate is None


def test_stresses_may_be_exact_rationals():
    sigma = [Fraction(1, 3), Fraction(7, 2)]
    assert np.array_equal(evaluate("cubic", sigma).feff, evaluate("cubic", [1 / 3, 3.5]).feff)


def test_no_numpy_warning_escapes():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        evaluate("exponential", [math.nan, -1.0, 0.0, 1e-300, 1e300, math.inf], errors="flag", estimate_error=True)
        evaluate("wlc", [math.nan, 0.0, 1e-300, 1e300, math.inf], errors="flag", estimate_error=True)


def test_weak_stresses_take_the_series_and_every_route_of_a_mixed_block_is_exact():
    """One block from 1e-12 to 1e6: the series below its radius, root finding above; every value
    against 20 digits of the exact route, to the promised accuracy, with an error estimate that
    covers the error actually made."""
    sigma = np.logspace(-12, 6, 19)
    res = evaluate("cubic", sigma, estimate_error=True)
    radius = prepare("cubic").trusted_series_radius()
    assert set(res.route[sigma <= radius]) == {SERIES} and set(res.route[sigma > radius]) == {ROOT}
    exact = np.array([float(feff_exact("cubic", repr(float(s)), 20).feff) for s in sigma])
    err = np.abs(res.feff / exact - 1)
    assert np.all(res.status == OK) and np.all(err <= TARGET_RTOL)
    assert np.all(err <= res.error_estimate + 4e-16)


def test_a_closed_form_outside_its_trusted_range_is_flagged_low_accuracy():
    plan = prepare("exponential")
    lo, hi = plan.closed_trust
    res = evaluate("exponential", [1.0, hi * 10], method="closed", estimate_error=True)
    assert res.error_estimate[0] == 4 * plan.closed_error and res.status[0] == OK
    assert res.error_estimate[1] == math.inf and res.status[1] == LOW_ACCURACY


def test_two_invalid_points_name_the_other_one():
    with pytest.raises(DomainError) as info:
        evaluate("cubic", [-1.0, math.nan, 1.0])
    assert str(info.value).endswith("(1 more invalid point(s); pass errors='flag' to get them flagged)")


def test_the_closed_form_is_trusted_up_to_and_at_the_end_of_its_range():
    plan = prepare("exponential")
    hi = plan.closed_trust[1]
    res = evaluate("exponential", [hi, math.nextafter(hi, math.inf)], method="closed", estimate_error=True)
    assert list(res.status) == [OK, LOW_ACCURACY]
    assert res.error_estimate[0] == 4 * plan.closed_error and res.error_estimate[1] == math.inf


@pytest.mark.parametrize("law, scale, base", [("wlc", 1.0, "wlc"), ("exponential", 1.0, "exponential"),
                                              ("1000*(exp(x) - 1)", 1000.0, "exp(x) - 1")])
def test_the_series_error_estimate_bounds_the_error_beyond_its_radius_and_tracks_it(law, scale, base):
    """Asked for the series past its trusted radius, the estimate (the series' last two terms over
    F_eff) must cover the error made, against 30 digits of the exact route, and stay within a factor
    100 of it: a bound that says nothing would be no estimate. f scaled by 1000 has the relative
    error of f at 1000 times the stress, so an estimate that is not relative shows there."""
    sigma = scale * prepare(base).trusted_series_radius() * np.array([10.0, 30.0])
    res = evaluate(law, sigma, method="series", estimate_error=True)
    exact = np.array([float(feff_exact(law, repr(float(s)), 30).feff) for s in sigma])
    err = np.abs(res.feff / exact - 1)
    assert np.all(err > 1e-11), err                      # truncation, not rounding, sets the error here
    assert np.all(err <= res.error_estimate) and np.all(res.error_estimate <= 100 * err), (err, res.error_estimate)
    assert np.all(res.status == LOW_ACCURACY)


def test_the_automatic_routes_include_the_ends_of_their_ranges():
    """At exactly the end of the closed form's trusted range, and at exactly the series' trusted
    radius, the automatic route still takes them; one ulp past, it does not."""
    hi = prepare("exponential").closed_trust[1]
    res = evaluate("exponential", [hi, math.nextafter(hi, math.inf)])
    assert res.route[0] == CLOSED and res.route[1] != CLOSED
    radius = prepare("wlc").trusted_series_radius()
    res = evaluate("wlc", [radius, math.nextafter(radius, math.inf)])
    assert list(res.route) == [SERIES, ROOT]


def test_a_stiffness_with_several_preimages_is_not_invertible_and_one_with_one_is_answered():
    """f = x + x^3 - x^5/2 + 7x^7/100 is odd, so k_nl = f' = 1 + 3x^2 - 5x^4/2 + 49x^6/100 rises,
    falls below k0 and rises again. F_eff at sigma = f(gamma) exists iff k_nl = k_lin = f'(gamma)
    has one root (then F_eff = sigma, the law being odd); the roots are counted here by numpy's
    polynomial roots in y = x^2, not by the evaluator's k_nl profile. The weak stresses are served
    by the series, which cannot see the other preimages: the profile must flag them."""
    from nsim_theory.numeric import NOT_INVERTIBLE, SOFTENED
    law = "x + x**3 - x**5/2 + 7*x**7/100"
    gamma = np.array([1e-3, 1e-2, 0.2, 0.5, 1.0, 1.5, 1.8, 2.0, 2.5, 3.0])
    sigma = gamma + gamma ** 3 - gamma ** 5 / 2 + 0.07 * gamma ** 7
    res = evaluate(law, sigma, errors="flag")
    for g, s, st, fe in zip(gamma, sigma, res.status, res.feff):
        k_lin = 1 + 3 * g ** 2 - 2.5 * g ** 4 + 0.49 * g ** 6
        roots = [y for y in np.roots([0.49, -2.5, 3.0, 1.0 - k_lin]) if abs(y.imag) < 1e-9 and y.real > 0]
        if k_lin <= 1.0:
            assert st == SOFTENED, (g, st)
        elif len(roots) == 1:
            assert st == OK and fe == pytest.approx(s, rel=1e-12), (g, st, fe, s)
        else:
            assert len(roots) == 3 and st == NOT_INVERTIBLE and np.isnan(fe), (g, st, len(roots))
    assert list(res.status).count(OK) == 3 and list(res.status).count(NOT_INVERTIBLE) == 6
