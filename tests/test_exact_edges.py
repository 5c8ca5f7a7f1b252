"""The exact route near a finite domain end (a pole of f) and at stresses up to 1e300.

Near an end x_e the roots gamma and x_eff are x_e - u with u tiny (the worm-like chain at
sigma = 1e62 has u ~ 5e-32), so a precision that does not pay for log10(x_e / u) digits
returns garbage (main printed 2.0569e62 for wlc at 1e62, the truth is 7.937e61).
The independent route below solves in the edge variable u itself, in log scale, with
mpmath.findroot (another root finder, another variable, its own sympy derivatives).
"""

from __future__ import annotations

import math
from functools import cache

import mpmath
import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from nsim_theory.exact import feff_exact, feff_fixed_precision
from nsim_theory.errors import ConvergenceError, DomainError
from nsim_theory.laws import Law
from nsim_theory.numeric import BEYOND_RANGE, OK, evaluate

x, u = sp.symbols("x u", positive=True)

DIGITS = 25

# laws with a finite end of the domain where f -> +inf (no sup f: every sigma is reachable)
EDGE_LAWS = {
    "wlc": "1/(4*(1 - x)**2) - 1/4 + x",
    "pole": "x/(1 - x)",
    "pole_cubic": "x + x**3/(1 - x)**2",
}


@cache
def _law(expr: str) -> Law:
    return Law(expr)     # one Law per expression: its float64 plan is prepared once


def _edge_route(expr: str, end, sigma, dps: int):
    """(F_eff, k_lin, u_gamma, u_eff) with x = end - u, found by findroot in t = log u
    (sigma a string or an mpf, read at ``dps`` digits)."""
    f = sp.sympify(expr, locals={"x": x})
    F = f.subs(x, end - u)                                   # f at x = end - u: 1 - (1 - u) is u exactly
    odd = (f.subs(x, end - u) - f.subs(x, -(end - u))) / 2
    k = sp.lambdify(u, -sp.diff(F, u), "mpmath")             # f'(x) = -dF/du
    knl = sp.lambdify(u, -sp.diff(odd, u), "mpmath")
    Fm = sp.lambdify(u, F, "mpmath")
    Om = sp.lambdify(u, odd, "mpmath")
    with mpmath.workdps(dps):
        sigma = mpmath.mpmathify(sigma)
        e = mpmath.mpf(sp.N(end, dps + 10))
        t_hi = mpmath.log(e) - mpmath.mpf(10) ** -6           # x just above 0, where f < sigma

        def solve(g, target):
            t_lo = -mpmath.log(target) - 20                  # u below 1/target: g above target there
            phi = lambda t: mpmath.log(g(mpmath.exp(t))) - mpmath.log(target)  # noqa: E731
            assert phi(t_lo) > 0 > phi(t_hi)
            return mpmath.exp(mpmath.findroot(phi, (t_lo, t_hi), solver="anderson"))

        ug = solve(Fm, sigma)
        k_lin = k(ug)
        ue = solve(knl, k_lin)
        return Om(ue), k_lin, ug, ue


def _rel(a, b) -> mpmath.mpf:
    return abs(a / b - 1)


stresses = st.floats(min_value=0.0, max_value=300.0).map(lambda e: mpmath.mpf(10) ** mpmath.mpf(e))


@settings(max_examples=30)
@given(name=st.sampled_from(sorted(EDGE_LAWS)), sigma=stresses)
def test_exact_has_its_digits_near_a_pole(name, sigma):
    """feff_exact to 25 digits agrees with the edge-variable findroot route for sigma in [1, 1e300];
    main failed at wlc, sigma = 1e62 (2.0569e62 vs 7.937e61) and raised ZeroDivisionError at 1e100."""
    law = _law(EDGE_LAWS[name])
    assert law.domain[1] == 1.0 and math.isinf(law.sigma_max)
    with mpmath.workdps(40):
        s = +sigma
    p = feff_exact(law, s, DIGITS)
    dps = 2 * DIGITS + 20 + int(2 * mpmath.log10(s))
    feff, k_lin, ug, ue = _edge_route(EDGE_LAWS[name], sp.Integer(1), s, dps)
    tol = mpmath.mpf(10) ** -(DIGITS - 1)
    with mpmath.workdps(dps):
        assert _rel(p.feff, feff) < tol, (name, s, p.feff, feff)
        assert _rel(p.k_lin, k_lin) < tol, (name, s, p.k_lin, k_lin)
        # the roots themselves are resolved down to their distance from the end
        assert _rel(1 - p.gamma, ug) < tol and _rel(1 - p.x_eff, ue) < tol
    # the float64 route, where it answers, agrees to float precision
    res = evaluate(law, np.array([float(s)]), errors="flag")
    if np.isfinite(res.feff[0]):
        assert abs(res.feff[0] / float(feff) - 1) < 1e-10, (name, float(s), res.feff[0], float(feff))


@pytest.mark.parametrize("sigma", ["1e40", "1e46", "1e62", "1e100", "1e300"])
def test_wlc_is_2_to_the_minus_third_at_large_stress(sigma):
    """The regressions by value: F_eff/sigma of the worm-like chain -> 2^(-1/3) (f ~ 1/(4u^2)),
    and at these stresses the corrections are below 25 digits' reach only from 1e50 on, so the
    full check is against the edge route."""
    p = feff_exact(Law("wlc"), sigma, DIGITS)
    feff, k_lin, _, _ = _edge_route(EDGE_LAWS["wlc"], sp.Integer(1), sigma, 400)
    with mpmath.workdps(40):
        assert _rel(p.feff, feff) < mpmath.mpf(10) ** -(DIGITS - 1)
        assert _rel(p.k_lin, k_lin) < mpmath.mpf(10) ** -(DIGITS - 1)
        assert _rel(p.ratio, mpmath.cbrt(mpmath.mpf(1) / 2)) < mpmath.mpf("1e-10")


@pytest.mark.parametrize("expr, end", [("tan(x)", sp.pi / 2), ("tan(2*x)/2 + x", sp.pi / 4)])
def test_a_pole_at_an_irrational_end_is_reached_by_both_routes(expr, end):
    """tan on its natural domain: the float end 1.5707963267948966 stands for pi/2, so sup f is
    +inf and every stress has an answer (main said sup f = 5.2e16, refused between tan(float end)
    = 1.633e16 and it, and the float64 route printed 1000000029078.592 for 1e12). Both routes
    against the edge route in u = pi/2 - x; the float64 one up to where k_lin = 1 + sigma^2
    leaves the float64 range."""
    law = _law(expr)
    assert law.sigma_max == math.inf
    sigmas = ["1e3", "1e12", "1.7e16", "1e17", "1e100", "1e300"]
    fast = evaluate(law, np.array([float(s) for s in sigmas]), errors="flag", estimate_error=True)
    for i, sigma in enumerate(sigmas):
        p = feff_exact(law, sigma, DIGITS)
        feff, k_lin, _, _ = _edge_route(expr, end, sigma, 2 * DIGITS + 20 + int(2 * mpmath.log10(float(sigma))))
        with mpmath.workdps(60):
            assert _rel(p.feff, feff) < mpmath.mpf(10) ** -(DIGITS - 1), (sigma, p.feff, feff)
            assert _rel(p.k_lin, k_lin) < mpmath.mpf(10) ** -(DIGITS - 1)
        if float(sigma) < 1e150:
            assert fast.status[i] == 0, (sigma, fast.message)
            assert math.isclose(fast.feff[i], float(feff), rel_tol=1e-14), (sigma, fast.feff[i], feff)


def test_an_algebraic_end_is_inside_the_break_and_exact():
    """x/sqrt(2 - x^2): main rounded the root of 2 - x^2 through a float to 1.4142135623730951,
    above sqrt(2), and sigma_max raised TypeError (f there is complex). The end is sqrt(2) now:
    F_eff = sigma (an odd law), beyond f at the float end (~1.3e16). The float64 edge kernels
    keep the cancellation 2 - (sqrt(2) - y)^2 (sympy does not expand it): there the float64
    route must flag, never return a wrong value as ok."""
    law = _law("x/sqrt(2 - x**2)")
    assert law.domain[1] < math.sqrt(2) * (1 + 1e-16) and sp.sqrt(2) - sp.Rational(law.domain[1]) > 0
    assert law.sigma_max == math.inf
    for sigma in ("1e10", "1e20"):
        with mpmath.workdps(30):
            assert _rel(feff_exact(law, sigma, DIGITS).feff, mpmath.mpf(sigma)) < mpmath.mpf(10) ** -(DIGITS - 1)
    sigma = np.array([1.0, 1e3, 1e10, 1e20])
    fast = evaluate(law, sigma, errors="flag", estimate_error=True)
    ok, usable = fast.ok, fast.usable
    assert np.allclose(fast.feff[ok], sigma[ok], rtol=1e-13, atol=0), fast.message
    assert np.all(np.abs(fast.feff[usable] / sigma[usable] - 1) <= 2 * fast.error_estimate[usable]), fast.message


def test_a_pole_not_recognised_ends_the_domain_at_its_float():
    """Where the pole of f is not an exact number sympy recognises (x + x^3 = pi/2), the domain
    ends at the float below it: sup f is f there, finite, and both routes refuse beyond it."""
    law = _law("tan(x + x**3)")
    top = law.sigma_max
    with mpmath.workdps(40):
        end = mpmath.mpf(law.domain[1])
        assert math.isfinite(top) and _rel(mpmath.mpf(top), mpmath.tan(end + end**3)) < 1e-15
    p = feff_exact(law, repr(top * 0.999), DIGITS)
    with mpmath.workdps(40):
        assert p.gamma < end
    with pytest.raises(DomainError, match="beyond"):
        feff_exact(law, repr(top * 1.001), DIGITS)
    assert list(evaluate(law, [top * 1.001, 2 * top], errors="flag").status) == [2, 2]   # BEYOND_RANGE


def test_an_unbounded_law_is_never_beyond_range():
    """log_stiffening (f ~ x^2 log x, no finite end): at sigma = 1e300 main raised DomainError
    'beyond the range of the map' (the doubling bracket stopped at 2^(4 prec)). Checked against
    findroot on the tension branch in t = log x and against the float64 route."""
    law = Law("log_stiffening")
    p = feff_exact(law, "1e300", DIGITS)
    f = lambda y: y + y**2 + y**2 * mpmath.log(1 + y)  # noqa: E731   the tension branch, a = 1
    df = lambda y: 1 + 2 * y + 2 * y * mpmath.log(1 + y) + y**2 / (1 + y)  # noqa: E731   by hand
    fodd = lambda y: (f(y) + y / (1 - -y)) / 2           # noqa: E731   f(-y) = -y/(1 + y) (buckling branch)
    dfodd = lambda y: (df(y) + 1 / (1 + y) ** 2) / 2    # noqa: E731
    with mpmath.workdps(80):
        s = mpmath.mpf("1e300")
        t = mpmath.findroot(lambda t: mpmath.log(f(mpmath.exp(t))) - mpmath.log(s), 340)
        k_lin = df(mpmath.exp(t))
        te = mpmath.findroot(lambda t: mpmath.log(dfodd(mpmath.exp(t))) - mpmath.log(k_lin), 340)
        feff = fodd(mpmath.exp(te))
        assert _rel(p.k_lin, k_lin) < mpmath.mpf(10) ** -(DIGITS - 1)
        assert _rel(p.feff, feff) < mpmath.mpf(10) ** -(DIGITS - 1)
    res = evaluate(law, np.array([1e300]), errors="raise")
    assert abs(res.feff[0] / float(feff) - 1) < 1e-10


def test_fixed_precision_names_an_unresolved_edge():
    """At a fixed 15 digits the wlc root at sigma = 1e100 (u ~ 5e-51) cannot be resolved: a typed
    ConvergenceError that says so (main raised an untyped ZeroDivisionError)."""
    with pytest.raises(ConvergenceError, match="closer than"):
        feff_fixed_precision(Law("wlc"), 1e100, 15)


# ------------------------------------------------- ends sympy solves, ends it does not
def test_an_exact_number_passes_at_any_precision():
    """mp_value went through a decimal string, which Python refuses past 4300 digits: the exact
    route of x + 3*tan(exp(x/sqrt(2)) - 1) at sigma = 1e150 raised TypeError there."""
    from nsim_theory.forms import mp_value
    with mpmath.workdps(6000):
        assert mp_value(1 + 3 * sp.sqrt(2) / 2) == 1 + 3 * mpmath.sqrt(2) / 2
        assert abs(mp_value(sp.pi) - mpmath.pi) < mpmath.mpf(10) ** -5990


def test_a_pole_found_by_solve_is_exact_and_reached_far_beyond_float64():
    """nsimplify misses sqrt(2)*log(1 + pi/2); with the float end the law claimed sup f = inf, but
    no precision reaches past f(float end) = 3.2e16: the exact route doubled its digits to 4096
    (200 s per try) and raised TypeError. sympy's solve recognises the end; F_eff -> sigma/sqrt(2)
    at a simple pole (the asymptote, an independent route)."""
    law = Law("x + 3*tan(exp(x/sqrt(2)) - 1)")
    assert sp.simplify(law.exact_end("hi") - sp.sqrt(2) * sp.log(1 + sp.pi / 2)) == 0
    assert math.isinf(law.sigma_max)
    p = feff_exact(law, 1e150, digits=20)
    with mpmath.workdps(40):
        assert abs(p.feff / p.sigma * mpmath.sqrt(2) - 1) < mpmath.mpf(10) ** -19     # sigma: the float 1e150
    res = evaluate(law, np.array([1e150]), errors="flag")
    assert res.status[0] == OK and math.isclose(res.feff[0], 1e150 / math.sqrt(2), rel_tol=1e-12)


def test_a_pole_left_as_its_float_has_the_finite_sup_every_route_refuses_beyond():
    """An end no search recognises stays its float, so sup f is f there (finite), and a stress
    beyond it is refused at once by both routes, not hunted for at ever more digits."""
    law = Law("x + 3*tan(exp(x/(3/7)) - 1)")
    with mpmath.workdps(60):
        hi = mpmath.mpf(law.domain[1])
        at_end = hi + 3 * mpmath.tan(mpmath.exp(7 * hi / 3) - 1)
    assert 1e15 < law.sigma_max < 1e18
    assert math.isclose(law.sigma_max, float(at_end), rel_tol=1e-12)
    with pytest.raises(DomainError, match="beyond the largest tension"):
        feff_exact(law, 1e30, digits=20)
    assert evaluate(law, np.array([1e30]), errors="flag").status[0] == BEYOND_RANGE
    p = feff_exact(law, 1e15, digits=20)       # below it: both routes, sigma/sqrt(2) to ~1e-15
    assert math.isclose(float(p.feff), 1e15 / math.sqrt(2), rel_tol=1e-9)
