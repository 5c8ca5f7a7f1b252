"""The vectorised F_eff evaluator: agreement with 50-digit mpmath, asymptotics, typed failures."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nsim_theory import CATALOG, ConvergenceError, DomainError, Law, NotInvertibleError, X
from nsim_theory.exact import feff_exact
from nsim_theory import symbolic
from nsim_theory import numeric as N
from nsim_theory.numeric import newton, root
from nsim_theory.numeric import (CLOSED, LOW_ACCURACY, OK, SERIES, STATUS_MESSAGES, ROUTE_NAMES,
                                 FeffArrays, evaluate, prepare)
from nsim_theory.strategies import laws, stresses

FAST = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
CATALOG_LAWS = [name for name in CATALOG if name != "linear"]
GRID = np.logspace(-12, 8, 31)


@pytest.fixture(scope="module")
def references():
    """50-digit F_eff of every catalog law on GRID (the reference of the stability map too)."""
    return {name: np.array([float(feff_exact(name, s, 50).feff) for s in GRID]) for name in CATALOG_LAWS}


@pytest.mark.parametrize("name", CATALOG_LAWS)
def test_catalog_laws_agree_with_50_digit_mpmath(name, references):
    res = evaluate(name, GRID, estimate_error=True)
    err = np.abs(res.feff - references[name]) / references[name]
    assert np.all(res.ok), res.message
    assert err.max() <= 1e-13
    # the per-point estimate bounds the error actually made
    assert np.all(err <= res.error_estimate), (GRID[err > res.error_estimate], err[err > res.error_estimate])
    assert np.all(res.error_estimate <= N.TARGET_RTOL)


@pytest.mark.parametrize("name", CATALOG_LAWS)
def test_root_route_alone_is_accurate_too(name, references):
    """No route hides behind another: root finding by itself reaches 1e-13 on the whole grid."""
    res = evaluate(name, GRID, method="root", estimate_error=True)
    err = np.abs(res.feff - references[name]) / references[name]
    assert err.max() <= 1e-13
    assert np.all(err <= res.error_estimate)


@FAST
@given(laws(), st.data())
def test_float64_agrees_with_mpmath_to_the_estimated_error(law, data):
    sigma = data.draw(stresses(law, min_value=1e-12, max_value=1e8))
    res = evaluate(law, [sigma], errors="flag", estimate_error=True)
    assert res.status[0] == OK, res.message
    ref = float(feff_exact(law, sigma, 30).feff)
    err = abs(res.feff[0] - ref) / ref
    assert err <= res.error_estimate[0] <= N.TARGET_RTOL


@FAST
@given(laws())
def test_feff_is_increasing_in_sigma(law):
    s = np.logspace(-12, min(8.0, math.log10(law.sigma_max) - 1e-9), 400)
    res = evaluate(law, s)
    assert np.all(np.diff(res.feff) > 0)
    assert np.all(np.diff(res.x_eff) > 0)
    assert np.all(np.diff(res.k_lin) >= 0)


def _weak_prefactor(law: Law) -> float:
    """sqrt(k0 a2 / a3) for f = k0 (x + a2/2 x^2 + a3/3 x^3 + ...): a2 = f''(0)/k0, a3 = f'''(0)/(2 k0)."""
    k0 = law.numeric_view.k0_exact
    a2 = sp.diff(law.f, X, 2).subs(X, 0) / k0
    a3 = sp.diff(law.f, X, 3).subs(X, 0) / (2 * k0)
    return float(sp.sqrt(k0 * a2 / a3))


@FAST
@given(laws(families=["polynomial", "exponential", "wlc"], a2=st.sampled_from([0.25, 1.0, 2.0])))
def test_weak_regime_is_sqrt_sigma_with_the_derived_prefactor(law):
    """F_eff ~ sqrt(k0 a2/a3) sqrt(sigma) (SI Eq. 23 prints it without sqrt(a2/a3))."""
    pref = _weak_prefactor(law)
    s = np.array([1e-14, 1e-12, 1e-10])
    feff = evaluate(law, s).feff
    assert np.allclose(feff / np.sqrt(s), pref, rtol=1e-4)      # the leading term: the next is ~sqrt(sigma)
    # each value to the promised accuracy against 20 digits of the exact route
    exact = [float(feff_exact(law, repr(float(v)), 20).feff) for v in s]
    assert np.allclose(feff, exact, rtol=N.TARGET_RTOL, atol=0)
    # and the series the evaluator uses starts with the same term
    ws = prepare(law).series
    assert ws.leading_power == 0.5
    assert ws.leading_coefficient == pytest.approx(pref, rel=1e-12)


def test_paper_eq23_prefactor_is_wrong_when_a2_differs_from_a3():
    law = Law("polynomial", a2=2.0, a3=0.5)
    s = 1e-12
    ratio = evaluate(law, [s]).feff[0] / math.sqrt(s)
    assert ratio == pytest.approx(2.0, rel=1e-5)       # sqrt(a2/a3) = 2, not 1


def _strong_limit(family: str, p: dict) -> float:
    """b = q^(1 - alpha), q = (1 + c)/2, c = -lim f(-x)/f(x), alpha = lim f'^2/(f f''), per family."""
    if family == "exponential":
        return 1.0                                    # q = 1/2, alpha = 1
    if family == "polynomial":
        return 1.0                                    # odd leading term: c = 1, q = 1
    if family == "wlc":
        return 0.5 ** (1 - 2 / 3)                      # c = 0, alpha = 2/3
    if family == "powerlaw_buckling":
        return 0.5 ** (1 - p["n"] / (p["n"] - 1))      # c = 0, alpha = n/(n-1)
    raise ValueError(family)


@FAST
@given(st.sampled_from(["exponential", "polynomial", "wlc", "powerlaw_buckling"]), st.data())
def test_ratio_tends_to_the_strong_regime_limit(family, data):
    law = data.draw(laws(families=[family]))
    b = _strong_limit(family, law.params)
    r = evaluate(law, [1e6, 1e10, 1e15]).ratio
    gaps = np.abs(r - b) / b
    assert gaps[-1] < 2e-2
    assert gaps[-1] <= gaps[0] or gaps[0] < 1e-10


def test_strong_limit_matches_the_symbolic_module():
    """F_eff / sigma approaches b slowly (2 % at 1e15), so the values themselves are checked
    against 20 digits of the exact route, to the promised accuracy."""
    for name in ("exponential", "wlc", "powerlaw_buckling"):
        b = float(symbolic.strong_regime(name).b)
        res = evaluate(name, [1e10, 1e15])
        assert res.ratio[1] == pytest.approx(b, rel=2e-2)
        exact = [float(feff_exact(name, s, 20).feff) for s in ("1e10", "1e15")]
        assert res.feff == pytest.approx(exact, rel=N.TARGET_RTOL)


def test_series_matches_the_symbolic_weak_series():
    for name in ("exponential", "wlc", "quintic"):
        terms = symbolic.weak_series(Law(name), sp.Rational(5, 2))
        ws = prepare(name).series
        for t in terms:
            j = int(t.power * ws.p)
            assert ws.feff[j] == pytest.approx(float(t.coefficient), rel=1e-12, abs=1e-300)


# ---------------------------------------------------------------- failure is typed or flagged
@pytest.mark.parametrize("sigma, error", [(-1.0, DomainError), (np.nan, DomainError), (np.inf, DomainError)])
def test_bad_stresses_raise_domain_error(sigma, error):
    with pytest.raises(error):
        evaluate("exponential", [1.0, sigma])


def test_linear_odd_part_raises_not_invertible():
    with pytest.raises(NotInvertibleError, match="odd part"):
        evaluate("x + x**2", [0.5])
    res = evaluate("linear", [0.5, 1.0], errors="flag")
    assert np.all(res.status == N.NOT_INVERTIBLE) and np.all(np.isnan(res.feff))


def test_softened_points_are_domain_errors():
    law = Law("polynomial", a2=-1.0, a3=1.0)     # k_lin < k0 while a2 gamma dominates
    with pytest.raises(DomainError, match="softens"):
        evaluate(law, [1e-3])
    res = evaluate(law, [1e-3, 10.0], errors="flag")
    assert res.status[0] == N.SOFTENED and res.status[1] == OK


def test_beyond_sup_f_is_flagged():
    law = Law("x + x**3/3", domain=(-1, 1))
    res = evaluate(law, [1.0, 4 / 3, 2.0], errors="flag")
    assert list(res.status) == [OK, N.BEYOND_RANGE, N.BEYOND_RANGE]


def test_non_convergence_is_a_convergence_error(monkeypatch):
    plan = prepare("quintic")
    monkeypatch.setattr(newton, "_safeguarded", lambda *a, **k: (a[3], np.zeros(a[2].size, bool),
                                                                   np.full(a[2].size, np.inf)))
    monkeypatch.setattr(root, "newton_solve", _never_converges)
    with pytest.raises(ConvergenceError):
        evaluate(plan.law, [5.0], method="root")
    res = evaluate(plan.law, [5.0], method="root", errors="flag")
    assert res.status[0] == N.NOT_CONVERGED and np.isnan(res.feff[0])


def _never_converges(fun, dfun, target, x0, lo, hi, fast_steps=2):
    return x0, np.zeros(target.size, bool), np.full(target.size, np.inf)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(0.0)), min_size=1, max_size=30))
def test_no_silent_nan(values):
    res = evaluate("wlc", values, errors="flag")
    finite = np.isfinite(res.feff)
    assert np.all(finite == res.usable)
    assert np.all((res.status != OK) | finite)
    assert set(np.unique(res.status)) <= set(STATUS_MESSAGES)
    assert set(np.unique(res.route)) <= set(ROUTE_NAMES)


def test_overflow_is_flagged_not_hidden():
    res = evaluate("exponential", [1e300, 1.7e308], errors="flag")
    assert res.status[0] == OK and res.feff[0] == pytest.approx(1e300, rel=1e-12)
    assert res.status[1] == N.OVERFLOW          # k_lin = 50 (1 + sigma) is beyond float64
    with pytest.raises(DomainError, match="float64"):
        evaluate("exponential", [1.7e308])


def test_extreme_stresses_use_the_edge_and_extended_routes():
    wlc = evaluate("wlc", [1e30, 1e100], estimate_error=True)
    assert np.all(wlc.route == N.EDGE) and np.all(wlc.ratio == pytest.approx(0.5 ** (1 / 3), rel=1e-12))
    # sigma ~ 1e205: y = 1 - gamma ~ 4e-103, f''(gamma) ~ y^-4 overflows float64 -> long double
    w = evaluate("wlc", [1.26e205], estimate_error=True)
    assert w.route[0] == N.EXTENDED and w.status[0] == OK
    assert w.ratio[0] == pytest.approx(0.5 ** (1 / 3), rel=1e-12)
    q = evaluate("quintic", [1.7e308])
    assert q.ok[0] and q.ratio[0] == pytest.approx(1.0, rel=1e-12)


# ---------------------------------------------------------------- routes and the result object
def test_series_is_used_only_inside_its_radius():
    for name in CATALOG_LAWS:
        plan = prepare(name)
        res = evaluate(name, np.logspace(-14, 2, 200))
        assert np.all(res.sigma[res.route == SERIES] <= plan.series.radius)


def test_forced_series_outside_its_radius_reports_low_accuracy():
    plan = prepare("quintic")
    s = np.array([plan.series.radius / 10, plan.series.radius * 1e3])
    res = evaluate("quintic", s, method="series", estimate_error=True)
    assert res.status[0] == OK and res.status[1] == LOW_ACCURACY
    ref = float(feff_exact("quintic", s[1], 30).feff)
    assert abs(res.feff[1] / ref - 1) > 1e-12    # it really is inaccurate there


def test_closed_form_route_for_the_exponential():
    res = evaluate("exponential", np.logspace(-12, 6, 50))
    assert np.all(res.route == CLOSED)
    s = res.sigma
    assert np.allclose(res.feff, np.sqrt(s * (s + 2)), rtol=1e-15)


def test_shape_scalar_and_result_object():
    res = evaluate("wlc", np.ones((2, 3)))
    assert res.feff.shape == (2, 3) and res.status.dtype == np.int8
    assert isinstance(res, FeffArrays) and res.success and "ok" in res.message
    one = evaluate("wlc", 1.0)
    assert one.feff.shape == () and one.ratio == pytest.approx(one.feff / 1.0)
    assert evaluate("cubic", [0.0]).ratio[0] == 1.0 and evaluate("wlc", [0.0]).ratio[0] == np.inf
    with pytest.raises(ValueError, match="errors"):
        evaluate("wlc", [1.0], errors="ignore")
    with pytest.raises(ValueError, match="method"):
        evaluate("wlc", [1.0], method="magic")
    with pytest.raises(NotInvertibleError, match="closed form"):
        evaluate("quintic", [1.0], method="closed")


@pytest.mark.parametrize("family", ["exponential", "wlc", "polynomial", "powerlaw_buckling"])
def test_a_family_plan_gives_the_values_of_a_law_prepared_on_its_own(family):
    """A law whose shape was prepared for another law of its family (forms, compiled kernels,
    the choice of forms shared) against the same law prepared from a cold start."""
    from nsim_theory.bench.laws import FAMILY_DRAWS, clear_shape_caches
    from nsim_theory.strategies import law_from_family
    rng = np.random.default_rng(7)
    first, second = FAMILY_DRAWS[family](rng), FAMILY_DRAWS[family](rng)
    sigma = np.logspace(-10, 6, 33)
    clear_shape_caches()
    evaluate(law_from_family(family, **first), [1.0])
    shared = evaluate(law_from_family(family, **second), sigma, errors="flag", estimate_error=True)
    clear_shape_caches()
    own = evaluate(law_from_family(family, **second), sigma, errors="flag", estimate_error=True)
    assert np.array_equal(shared.status, own.status)
    ok = own.usable
    tol = np.maximum(shared.error_estimate[ok] + own.error_estimate[ok], 4 * np.finfo(float).eps)
    assert np.all(np.abs(shared.feff[ok] - own.feff[ok]) <= tol * own.feff[ok])


@pytest.mark.parametrize("text", [
    "x + exp(x) + Piecewise((x, x >= 1), (1, True)) - 2",      # found by tests/test_expression_fuzz.py
    "Piecewise((x + x**3, x < 1), (4*x + x**5 - 3, True))",
    "Piecewise((x + x**3, Abs(x) < 1), (x + x**3 + (Abs(x) - 1)**3*sign(x), True))",   # both sides switch
])
def test_a_piecewise_law_switching_away_from_0_is_right_beyond_the_switch(text):
    """The kernels were built from the branch at 0 and used beyond the switch: main gave
    F_eff(3) = 4.486 flagged ok for the first law (the exact route: 5.5652). Against feff_exact
    below and above the switch, and the values marked usable must hold their estimate."""
    law = Law(text)
    sigma = np.array([1e-6, 0.3, 2.0, 3.0, 100.0])
    res = evaluate(law, sigma, errors="flag", estimate_error=True)
    assert res.usable.sum() >= 4, res.message
    for i, s in enumerate(sigma):
        if res.usable[i]:
            ref = float(feff_exact(law, float(s), 20).feff)
            assert abs(res.feff[i] / ref - 1) <= max(1e-12, 2 * res.error_estimate[i]), (s, res.feff[i], ref)
