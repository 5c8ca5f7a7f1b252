"""A new law of a family reuses its family's plan: the values are those of the law
prepared on its own, and what each law now skips is decided by an independent route."""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings

from nsim_theory import Law, existence, shape_cache
from nsim_theory.parsing import X
from nsim_theory import numeric as N
from nsim_theory.numeric import kernels, preparation
from nsim_theory.bench.laws import FAMILY_DRAWS, clear_shape_caches, property_test
from nsim_theory.strategies import law_from_family, laws

SIGMA = np.logspace(-10, 6, 33)


def _agree(plan_res, own) -> None:
    """Same statuses, and every value within the sum of the two error estimates."""
    assert np.array_equal(plan_res.status, own.status)
    ok = own.usable
    tol = np.maximum(plan_res.error_estimate[ok] + own.error_estimate[ok], 4 * np.finfo(float).eps)
    assert np.all(np.abs(plan_res.feff[ok] - own.feff[ok]) <= tol * own.feff[ok])


@pytest.mark.parametrize("family", list(FAMILY_DRAWS))
def test_a_law_served_from_the_family_plan_on_disk_gives_the_values_of_a_law_prepared_on_its_own(
        family, tmp_path, monkeypatch):
    """The cache-hit path: another law of the family fills the disk cache, a fresh process state
    (every in-memory cache cleared) serves the law from it without redoing the rewrites; its
    values against the same law prepared cold with the disk cache off."""
    rng = np.random.default_rng(11)
    first, second = FAMILY_DRAWS[family](rng), FAMILY_DRAWS[family](rng)
    with shape_cache.using(None):
        clear_shape_caches()
        own = N.evaluate(law_from_family(family, **second), SIGMA, errors="flag", estimate_error=True)
    with shape_cache.using(tmp_path):
        clear_shape_caches()
        N.evaluate(law_from_family(family, **first), [1.0])
        assert list(tmp_path.rglob("rewrites-*.json"))
        clear_shape_caches()
        real = kernels.rewrites

        def rewrites(expr):
            stored = shape_cache.entry_path("rewrites", (expr,), tmp_path)
            assert not stored.is_file(), f"kernel rewrites of {expr} computed again although on disk"
            return real(expr)       # not stored: its first run was cut by a time limit
        monkeypatch.setattr(kernels, "rewrites", rewrites)
        served = N.evaluate(law_from_family(family, **second), SIGMA, errors="flag", estimate_error=True)
    clear_shape_caches()
    _agree(served, own)
    assert own.ok.sum() >= 30


_SERIES_LAWS = ["cubic", "exponential", "wlc", "powerlaw_buckling", "log_stiffening", "quintic", "x + x**2 + x**3",
                "sinh(x)", "tan(x)", "x + x**5/5", "x*exp(x**2)", "x + x*Abs(x)", "x + x**9",
                "Piecewise((x + x**3, x >= 0), (x/(1 - x), True))", "Piecewise((x + x**4, x >= 0), (x - x**2, True))"]


def _fresh_plan(law: Law) -> N.Plan:
    with np.errstate(all="ignore"):
        return preparation.build_plan(law, "none")    # not the cached one: its series must be unbuilt


def _weak_series_by_sympy(law: Law) -> tuple[bool, bool]:
    """Whether f has a weak series, from sympy's series expansion (not the plan's Taylor
    coefficients): ``(both branches of f at 0 are power series, k_lin - k0 and k_nl - k0 start
    with a positive term)``. The branches are f at x = t and x = -t for t > 0."""
    t = sp.Symbol("t", positive=True)
    view = law.numeric_view
    right, left = (view.substitute(view.branch(side)).subs(X, side * t) for side in (+1, -1))
    heads = [sp.series(piece, t, 0, 12).removeO() for piece in (right, left)]
    if not all(h.is_polynomial(t) and not h.has(sp.log, sp.Abs, sp.sign) for h in heads):
        return False, False
    odd = sp.expand((heads[0] - heads[1]) / 2)             # (f(t) - f(-t)) / 2
    k0 = sp.diff(heads[0], t).subs(t, 0)
    lead = [sp.Poly(sp.expand(sp.diff(h, t) - k0), t).terms()[-1][1] for h in (heads[0], odd)]
    return True, all(c > 0 for c in lead)


@pytest.mark.parametrize("expr", _SERIES_LAWS)
def test_the_float64_series_bound_is_above_the_radius_of_the_40_digit_series(expr):
    """The weak series is built only below the bound: the bound must not cut into its radius."""
    plan = _fresh_plan(Law(expr))
    assert plan.lazy_series is not None, "no weak series input"
    assert plan.series_bound >= plan.trusted_series_radius()


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(laws(families=list(FAMILY_DRAWS)))
def test_the_float64_series_bound_is_above_the_radius_for_drawn_laws(law):
    plan = _fresh_plan(law)
    assert plan.series_bound >= plan.trusted_series_radius()


@pytest.mark.parametrize("expr", _SERIES_LAWS)
def test_the_limit_of_feff_over_sigma_at_0_needs_no_series_and_is_the_series_limit(expr):
    """Also: every law here has Taylor branches at 0, so the plan holds a weak series input, and
    the series is built exactly where k_lin - k0 and k_nl - k0 start with a positive term."""
    law = Law(expr)
    taylor, positive = _weak_series_by_sympy(law)
    plan = _fresh_plan(law)
    assert taylor and plan.lazy_series is not None, "no weak series input"
    assert not plan.lazy_series.built
    cheap = plan.ratio_at_zero
    assert not plan.lazy_series.built            # it did not build the series to say so
    ws = plan.series
    assert (ws is not None) == positive
    assert cheap == (ws.ratio_at_zero if ws is not None else math.inf)
    assert plan.ratio_at_zero == cheap          # and the plan says the same once the series is built


def _knl_grid(law: Law) -> np.ndarray:
    m = law.odd_domain[1]
    return np.array([x for x in (10.0 ** (e / 40) for e in range(-240, 121)) if x < m])


@pytest.mark.parametrize("law", [
    law_from_family("exponential", k0=2.3, mu=13.629), law_from_family("wlc", k0=0.7, L=0.7123456),
    law_from_family("polynomial", k0=1.3, a2=0.4, a3=1.1, a5=0.3),
    law_from_family("powerlaw_buckling", k0=1.0, n=3.0, fb=1.2345678),
    law_from_family("powerlaw_buckling", k0=1.0, n=1.1, fb=100.0),       # k_nl rises, falls, rises
    Law("x + x**3/3 - 3/10*sin(3*x)**2*x"), Law("log_stiffening"), Law("x + x*Abs(x)"),
    Law("Piecewise((x + x**3, x >= 0), (x/(1 - x), True))"),
    Law("x + (a + b - c)*x**3", a=0.1, b=0.2, c=0.3),                     # f~'' = 0 exactly, 5.6e-17 x in float64
], ids=repr)
def test_the_signs_of_f_odd_second_derivative_taken_in_float64_are_those_of_30_digit_mpmath(law):
    xs = _knl_grid(law)
    with np.errstate(all="ignore"):
        fast = np.asarray(law.np.d2odd(xs.copy()), dtype=float) * np.ones(xs.size)
        decided = existence._sign_in_two_precisions(law, xs, fast)
    with mpmath.workdps(30):
        ref = np.array([float(mpmath.sign(law.mp.d2odd(mpmath.mpf(float(x))))) for x in xs])
    assert np.all((decided == 0) | (decided == ref))
    if law.params.get("c") == 0.3:
        assert not np.any(decided)                  # exact cancellation: every point left to mpmath
    elif np.finfo(np.longdouble).eps < np.finfo(float).eps:
        assert np.mean(decided != 0) > 0.5          # most points need no mpmath


def test_the_benchmark_property_test_holds():
    """The laws suite times this test; it must pass for the timing to mean anything."""
    property_test(8)()


def test_the_disk_cache_folder_and_switch_are_restored_after_a_block(tmp_path, monkeypatch):
    monkeypatch.setenv("NSIM_CACHE_DIR", str(tmp_path / "a"))
    was = shape_cache.enabled()
    with shape_cache.using(tmp_path / "b"):
        assert shape_cache.cache_dir() == tmp_path / "b" and shape_cache.enabled()
        with shape_cache.using(None):
            assert not shape_cache.enabled()
        assert shape_cache.enabled() and shape_cache.cache_dir() == tmp_path / "b"
    assert shape_cache.cache_dir() == tmp_path / "a" and shape_cache.enabled() == was
