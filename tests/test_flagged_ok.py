"""Every point the float64 evaluator flags ok is within TARGET_RTOL of the exact route.

Drawn laws with an exact finite end of the domain (poles, square-root ends, tan-like
compositions), scaled and shifted, at stresses from 1e-3 to 1e300, without an error
estimate (the default call): on main before numeric/edge.py, ``x/sqrt(2 - x**2)`` at
sigma = 1e5 was flagged ok with a relative error of 1.6e-6 (1.3e-4 at 1e8, by the extended
route), ``x + tan(exp(x) - 1)`` at 1e9 with 1.4e-7: the edge kernels computed what vanishes
at the end as a difference of O(1) numbers. The reference is :func:`feff_exact` (mpmath,
its own bracketing at a precision that pays for the distance to the end).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nsim_theory.exact import feff_exact
from nsim_theory.laws import Law
from nsim_theory.numeric import OK, TARGET_RTOL, evaluate

#: templates with an exact end c (and a scale a): f(x) = a * g(x) with g increasing, g(0) = 0
TEMPLATES = (
    "{a}*x/sqrt({c}**2 - x**2)",               # a square-root end at c
    "{a}*x/({c} - x)**(1/3) + x",              # a cube-root pole
    "{a}*x/(1 - x/{c})",                       # a simple pole
    "{a}*(1/(1 - x/{c})**2 - 1) + x",          # worm-like, shifted
    "{a}*tan(x/{c})",                          # a pole at c*pi/2
    "x + {a}*tan(exp(x/{c}) - 1)",             # a pole at c*log(1 + pi/2)
    "{a}*atanh(x/{c})",                        # a logarithmic end at c
    "{a}*(x + x**3)/sqrt(1 - (x/{c})**2)",     # a square-root end, odd
    "{a}*tan(x + x**3/{c})",                   # a pole sympy does not recognise: the float end
)
SCALES = ("1", "3", "1/7", "5/2")
ENDS = ("1", "2", "sqrt(2)", "3/7", "pi/3", "sqrt(3)/2")


@cache
def _law(expr: str) -> Law:
    return Law(expr)


@cache
def _exact(expr: str, sigma: float) -> float:
    return float(feff_exact(_law(expr), sigma, digits=20).feff)


def _check(expr: str, sigmas: np.ndarray) -> list[tuple[float, float]]:
    """(sigma, relative error) at every point flagged ok that misses TARGET_RTOL."""
    res = evaluate(_law(expr), sigmas, errors="flag")
    bad = []
    for s, value, status in zip(sigmas, res.feff, res.status):
        if status != OK:
            continue
        truth = _exact(expr, float(s))
        err = abs(value - truth) / abs(truth)
        if not err <= TARGET_RTOL:
            bad.append((float(s), err))
    return bad


@pytest.mark.parametrize("expr", ["x/sqrt(2 - x**2)", "x + tan(exp(x) - 1)", "tan(x + x**3)"])
def test_counterexamples_of_main(expr):
    """The two laws of issue 10 over the whole stress range (on main: 12 and 24 points ok but wrong,
    up to 8.8e-5 and 1.3e-4), and a pole whose end is a float (on main: 10 of 18, up to 1.4e-3)."""
    assert _check(expr, np.logspace(-3, 16, 39)) == []


@pytest.mark.parametrize("expr, sigma", [
    ("(5/2)*(x + x**3)/sqrt(1 - (x/(sqrt(3)/2))**2)", 9.48128048518401e146),   # main: 2.9e8, ok
    ("x/(1 - x/sqrt(2))", 1e65),     # main's feff_exact: ZeroDivisionError (the bracket rounded onto the pole)
])
def test_found_by_the_fuzz(expr, sigma):
    """Found by the property test below (random runs): on main the first was flagged ok at
    2.894e8 (the truth is 9.48e146; now OVERFLOW: k_lin ~ sigma**3 is beyond float64), the
    second raised an untyped ZeroDivisionError in the exact route."""
    assert _check(expr, np.array([sigma])) == []
    assert _exact(expr, sigma) == pytest.approx(sigma * (1 if "sqrt(3)" in expr else 2 ** -0.5), rel=1e-12)


@settings(max_examples=20, suppress_health_check=[HealthCheck.too_slow])
@given(template=st.sampled_from(TEMPLATES), a=st.sampled_from(SCALES), c=st.sampled_from(ENDS),
       logs=st.lists(st.floats(-3, 300), min_size=1, max_size=3))
def test_flagged_ok_is_within_target(template, a, c, logs):
    expr = template.format(a=a, c=f"({c})")
    sigmas = np.array(sorted(10.0 ** np.array(logs)))
    assert _check(expr, sigmas) == []
