"""Identities that hold exactly for whole families of laws, at any stress, on both routes.

Each is a statement about F_eff that needs no reference value: F_eff = sigma for every odd
law, the k0 scaling k0 f(x) -> k0 F_eff(sigma / k0) of SI Eq. 17, and the weak-regime
prefactor F_eff = sigma + a4/(2 a3) sigma^2 + O(sigma^3) of a law with a2 = 0. They are
drawn over sigma from 1e-300 up, where the cancellation k_lin - k0 is of order sigma^2 or
smaller and a route that does not pay for it loses every digit.
"""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nsim_theory import Law
from nsim_theory.exact import feff_exact
from nsim_theory.numeric import LOW_ACCURACY, NOT_CONVERGED, OK, evaluate
from nsim_theory.strategies import law_from_family, laws

DIGITS = 25
_SLOW = settings(max_examples=25, suppress_health_check=[HealthCheck.too_slow], deadline=None)

# odd laws: odd polynomials of several degrees and odd transcendental laws
_ODD = ["x + x**3/3", "x + x**3", "x + x**5", "x + x**3/3 + x**5/5", "x + x**9", "2*x + x**7/7",
        "sinh(x)", "sinh(3*x)/3", "x*cosh(x)", "x + x*Abs(x)", "x + x**3*Abs(x)"]
_odd_laws = st.sampled_from(_ODD)


def _log_sigma(lo: float = -300, hi: float = 8):
    return st.floats(lo, hi).map(lambda e: 10.0 ** e)


def _law(text: str) -> Law:
    return _LAWS.setdefault(text, Law(text))


_LAWS: dict[str, Law] = {}


@_SLOW
@given(_odd_laws, _log_sigma())
def test_odd_law_has_feff_equal_sigma_exact_route(text, sigma):
    p = feff_exact(_law(text), sigma, DIGITS)
    with mpmath.workdps(p.working_dps):
        assert abs(p.feff / p.sigma - 1) < mpmath.mpf(10) ** (1 - DIGITS), (text, sigma, p.feff)


@settings(max_examples=60, deadline=None)
@given(_odd_laws, st.lists(_log_sigma(), min_size=1, max_size=8))
def test_odd_law_has_feff_equal_sigma_float64_route(text, sigmas):
    r = evaluate(_law(text), np.array(sigmas), errors="flag", estimate_error=True)
    ok = r.status == OK
    # a value is either right or flagged; never a wrong value marked ok
    assert np.all(np.abs(r.feff[ok] / r.sigma[ok] - 1) < 1e-13), (text, r.sigma[ok], r.feff[ok])
    assert np.all(np.isin(r.status[~ok], [LOW_ACCURACY, NOT_CONVERGED])), (text, r.status)
    assert ok.mean() >= 0.5 or len(sigmas) < 2, (text, r.message)


_K0 = st.sampled_from([0.5, 2.0, 10.0, 1e3])
# a2 = 0 and odd polynomials are where k_lin - k0 ~ sigma^2 cancels: drawn on purpose
_SCALED_FAMILIES = st.one_of(laws(families=["polynomial", "exponential", "wlc"], k0=1.0),
                             laws(families=["polynomial"], k0=1.0, a2=0.0))


@_SLOW
@given(_SCALED_FAMILIES, _K0, st.data())
def test_k0_scaling_of_eq17_both_routes(base, k0, data):
    """F_eff of k0 f(x) at sigma is k0 F_eff of f at sigma / k0 (SI Eq. 17's k0 prefactor)."""
    family, params = _family_of(base)
    scaled = law_from_family(family, **{**params, "k0": k0})
    top = min(base.sigma_max, scaled.sigma_max / k0)
    e = data.draw(st.floats(-300, math.log10(min(top * (1 - 1e-9), 1e8))), label="log10 sigma/k0")
    s_base = 10.0 ** e
    with mpmath.workdps(40):
        s_scaled = mpmath.mpf(s_base) * mpmath.mpf(k0)   # exact product: the identity, not rounding
    a = feff_exact(base, s_base, DIGITS)
    b = feff_exact(scaled, s_scaled, DIGITS)
    with mpmath.workdps(40):
        assert abs(b.feff / (k0 * a.feff) - 1) < mpmath.mpf(10) ** (2 - DIGITS), (base, k0, s_base)
    if 1e-300 < float(s_scaled) < 1e300:
        fa = evaluate(base, np.array([s_base]), errors="flag")
        fb = evaluate(scaled, np.array([float(s_scaled)]), errors="flag")
        if fa.ok[0] and fb.ok[0]:
            assert abs(fb.feff[0] / (k0 * fa.feff[0]) - 1) < 1e-12, (base, k0, s_base, fa.feff, fb.feff)
            # and the two routes give the same law the same value (an identity alone cannot see
            # a route that is wrong the same way at both scales)
            assert abs(float(a.feff) / fa.feff[0] - 1) < 1e-11, (base, s_base, a.feff, fa.feff)
        assert fa.ok[0] == fb.ok[0], (base, k0, s_base, fa.message, fb.message)


def _family_of(law: Law) -> tuple[str, dict]:
    family = law.name.split("(", 1)[0]
    return family, dict(law.params)


_A3 = st.sampled_from([0.25, 1.0, 3.0])
_A4 = st.sampled_from([0.1, 1.0, 5.0])


@_SLOW
@given(_A3, _A4, st.floats(-300, -6))
def test_weak_prefactor_with_a2_zero_exact_route(a3, a4, e):
    """x + a3/3 x^3 + a4/4 x^4: F_eff = sigma (1 + a4/(2 a3) sigma + O(sigma^2)), to 30 digits."""
    law = _law(f"x + {a3}/3*x**3 + {a4}/4*x**4")
    sigma = 10.0 ** e
    p = feff_exact(law, sigma, 30)
    with mpmath.workdps(p.working_dps):
        c = mpmath.mpf(a4) / (2 * mpmath.mpf(a3))
        rel = abs(p.feff / (p.sigma * (1 + c * p.sigma)) - 1)
        assert rel < mpmath.mpf("1e-28") + 10 * (c * p.sigma) ** 2, (a3, a4, sigma, p.feff)
    if e > -14:   # where c sigma is above 1e-16 the prefactor itself is resolved
        p = feff_exact(law, sigma, int(-e) + 12)
        with mpmath.workdps(p.working_dps):
            got = (p.feff / p.sigma - 1) / p.sigma
            assert abs(got / c - 1) < 1e-4 + 100 * sigma, (a3, a4, sigma, got)


@settings(max_examples=60, deadline=None)
@given(_A3, _A4, st.floats(-300, -4))
def test_weak_prefactor_with_a2_zero_float64_route(a3, a4, e):
    law = _law(f"x + {a3}/3*x**3 + {a4}/4*x**4")
    sigma = 10.0 ** e
    r = evaluate(law, np.array([sigma]), errors="flag")
    assert r.ok[0], r.message
    want = sigma * (1 + a4 / (2 * a3) * sigma)
    assert abs(r.feff[0] / want - 1) < 1e-14 + 100 * (a4 / a3) ** 2 * sigma ** 2, (a3, a4, sigma, r.feff)


@pytest.mark.parametrize("a2", [1.17549e-38, 1e-100, 5e-300])
def test_a_tiny_quadratic_term_leads_at_small_sigma_in_both_routes(a2):
    """a2 far below the series' noise floor is still exact, and it leads as sigma -> 0
    (F_eff ~ sqrt(a2/a3) sqrt(sigma) below sigma ~ a2/a3): hypothesis found the float64 series
    dropping it (F_eff = sigma flagged ok at 1e-80, 20 orders of magnitude off)."""
    law = law_from_family("polynomial", a2=a2, a3=0.25, a5=0.1, k0=1.0)
    sigmas = np.array([1e-300, 1e-200, 1e-80, 1e-40, 1e-27, 1e-5, 1e-1])
    r = evaluate(law, sigmas, errors="flag", estimate_error=True)
    for s, value, status in zip(sigmas, r.feff, r.status):
        truth = feff_exact(law, float(s), 20).feff
        if status == OK:
            assert abs(value / float(truth) - 1) < 1e-12, (a2, s, value, truth)
    assert (r.status == OK).mean() >= 0.8, r.status
