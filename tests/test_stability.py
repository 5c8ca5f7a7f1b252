"""The stability map pins where each method fails, and the evaluator stays inside the safe zones."""

from __future__ import annotations

import numpy as np
import pytest

from nsim_theory import numeric as N
from nsim_theory.stability import (FAILURES, LEAVES_DOMAIN, LOSES_DIGITS, OK_, UNAVAILABLE, default_methods,
                                   stability_map, trusted_intervals)

SIGMA = np.logspace(-12, 8, 21)
FLOATS = {k: v for k, v in default_methods(series_orders=(2, 4, 8), mp_dps=()).items()}


@pytest.fixture(scope="module", params=["exponential", "quintic", "wlc"])
def smap(request):
    return stability_map(request.param, sigma=SIGMA, methods=FLOATS, timing_points=2000)


def test_auto_and_root_are_trusted_over_the_whole_grid(smap):
    for name in ("auto", "root (float64)"):
        r = smap.methods[name]
        assert r.trusted == [(SIGMA[0], SIGMA[-1])], (name, r.max_error)
        assert r.max_error <= 1e-13


def test_naive_float64_loses_digits_at_small_stress(smap):
    """k_lin - k0 by subtraction loses ~log10(k0/(k_lin - k0)) digits: untrusted below ~1e-4."""
    r = smap.methods["root (naive float64)"]
    small = SIGMA <= 1e-6
    assert np.all(r.failure[small] == LOSES_DIGITS)
    assert r.rel_error[0] > 1e-10                     # at 1e-12 up to eps/1e-12 ~ 1e-4
    assert r.trusted and r.trusted[0][0] >= 1e-6


def test_series_is_trusted_only_inside_a_radius_that_grows_with_order(smap):
    tops = []
    for order in (2, 4, 8):
        r = smap.methods[f"series order {order}"]
        assert len(r.trusted) == 1 and r.trusted[0][0] == SIGMA[0]     # one interval, from the bottom
        top = r.trusted[0][1]
        assert np.all(r.failure[SIGMA > top * 100] == LOSES_DIGITS)    # and it really fails beyond
        tops.append(top)
    assert tops[0] < tops[1] < tops[2]


@pytest.mark.parametrize("name", ["exponential", "quintic", "wlc", "powerlaw_buckling"])
def test_the_evaluators_series_radius_is_where_the_full_series_is_accurate(name):
    """Inside its radius the full series (every term the evaluator keeps) meets 1e-14; far out it fails."""
    radius = N.prepare(name).series.radius
    s = np.concatenate([radius * np.logspace(-10, 0, 6), radius * np.array([1e3, 1e4])])
    m = stability_map(name, sigma=s, methods={"series (all terms)": default_methods(
        series_orders=(99,), mp_dps=())["series order 99"]}, tol=1e-14, timing_points=10)
    r = m.methods["series (all terms)"]
    assert np.all(r.failure[:6] == OK_), r.rel_error
    assert np.all(r.failure[6:] == LOSES_DIGITS), r.rel_error


def test_mpmath_at_fixed_precision_loses_digits_like_float64():
    m = stability_map("quintic", sigma=SIGMA, methods={k: v for k, v in default_methods(
        series_orders=(), mp_dps=(15, 30)).items() if k.startswith("mpmath")}, timing_points=10)
    r15, r30 = m.methods["mpmath dps=15"], m.methods["mpmath dps=30"]
    assert r15.failure[0] == LOSES_DIGITS and r15.rel_error[0] > 1e-8
    assert r30.trusted == [(SIGMA[0], SIGMA[-1])]


def test_closed_forms_exponential_stable_vs_sympy_solve(monkeypatch):
    # sympy.solve runs under a wall-clock budget (8 s) that a loaded machine can exhaust; the
    # budget is not what this test is about, so it is lifted instead of skipping when it runs out
    from nsim_theory import symbolic
    chain = symbolic.closed_chain
    monkeypatch.setattr(symbolic, "closed_chain", lambda law, seconds=8.0: chain(law, seconds=600.0))
    m = stability_map("exponential", sigma=SIGMA, methods={k: v for k, v in FLOATS.items()
                                                           if k.startswith("closed")}, timing_points=100)
    stable = m.methods["closed (stable)"]
    assert stable.trusted == [(SIGMA[0], SIGMA[-1])]
    solved = m.methods["closed (sympy.solve)"]
    assert solved.failure[0] != UNAVAILABLE, solved.note
    # ((s + sqrt(s)sqrt(s+2) + 1)^2 - 1) / (...) cancels at small sigma
    assert solved.failure[0] == LOSES_DIGITS


def test_closed_form_unavailable_is_reported_not_hidden():
    m = stability_map("quintic", sigma=SIGMA[:5], methods={"closed (stable)": FLOATS["closed (stable)"]},
                      timing_points=10)
    r = m.methods["closed (stable)"]
    assert np.all(r.failure == UNAVAILABLE) and "closed form" in r.note and r.trusted == []


def test_points_outside_the_domain_are_classified():
    from nsim_theory import Law
    m = stability_map(Law("x + x**3/3", domain=(-1, 1)), sigma=[0.5, 1.0, 1.3, 2.0],
                      methods={"auto": FLOATS["auto"]}, timing_points=10)
    assert list(m.sigma) == [0.5, 1.0, 1.3]            # the grid is cut at sup f
    assert np.all(m.methods["auto"].failure == OK_)
    assert FAILURES[LEAVES_DOMAIN] == "leaves the domain"


def test_trusted_intervals():
    s = np.array([1, 2, 3, 4, 5.0])
    assert trusted_intervals(s, np.array([1, 1, 0, 1, 1], bool)) == [(1, 2), (4, 5)]
    assert trusted_intervals(s, np.zeros(5, bool)) == []
