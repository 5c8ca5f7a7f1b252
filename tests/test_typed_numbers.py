"""Decimals typed in a law string are the numbers they spell, and every route takes a finite
end of the domain from one place (Law.exact_end): pi/2 for tan(x), not its float.

On main ``x/(1 - x/0.7123456)`` kept a 15-digit Float: sup f came out 2.1e14 for a law with a
pole (``x/sqrt(2.0 - x**2)``: 5.8e13), and the claims' and the reference's independent routes
solved up to the float end 1.5707963267948966 of tan, where tan is 1.6e16: no stress above it.
"""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
import sympy as sp

from nsim_theory.claims._tools import chain
from nsim_theory.exact import feff_exact
from nsim_theory.laws import Law
from nsim_theory.numeric import evaluate
from nsim_theory.parsing import parse_law_expression
from nsim_theory.reference.theory import independent_chain


@pytest.mark.parametrize("typed, exact", [
    ("x/(1 - x/0.7123456)", "x/(1 - x*10000000/7123456)"),
    ("x/sqrt(2.0 - x**2)", "x/sqrt(2 - x**2)"),
    ("tan(1.0*x)", "tan(x)"),
    ("x + 1e-3*x**3", "x + x**3/1000"),
    ("x + .5*x**2 + 3.*x**3", "x + x**2/2 + 3*x**3"),
])
def test_typed_decimal_is_the_number_it_spells(typed, exact):
    assert sp.simplify(parse_law_expression(typed) - parse_law_expression(exact)) == 0
    assert not parse_law_expression(typed).atoms(sp.Float)


@pytest.mark.parametrize("typed", ["x/(1 - x/0.7123456)", "x/sqrt(2.0 - x**2)", "tan(1.0*x)"])
def test_a_typed_pole_has_no_finite_sup(typed):
    law = Law(typed)
    assert law.sigma_max == math.inf
    s = 1e20
    value = evaluate(law, np.array([s])).feff[0]
    truth = float(feff_exact(law, s, digits=20).feff)
    assert abs(value - truth) <= 1e-12 * truth


def test_exact_end_is_one_place():
    law = Law("tan(x)")
    assert law.exact_end("hi") == sp.pi / 2 and law.exact_end("lo") == -sp.pi / 2
    assert law.exact_end("odd") == sp.pi / 2
    assert Law("x + tan(exp(x) - 1)").exact_end("lo") == -sp.oo
    with mpmath.workdps(40):
        assert abs(law.mp_end() - mpmath.pi / 2) < mpmath.mpf(10) ** -38
    assert Law("cubic").mp_end() == mpmath.inf


def test_independent_routes_reach_beyond_the_float_end():
    """tan at the float end 1.5707963267948966 is 1.633e16: sigma = 1e20 needs the exact end."""
    law = Law("tan(x)")
    truth = feff_exact(law, "1e20", digits=25).feff
    ref = independent_chain(law, "1e20")["feff"]
    assert abs(ref - truth) / truth < mpmath.mpf(10) ** -20
    claims = chain(law, "1e20").feff
    assert abs(claims - truth) / truth < 1e-8
