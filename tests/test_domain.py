"""The natural domain of a law (nsim_theory.domain), checked against sympy and hand values."""

from __future__ import annotations

import math

import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from sympy.calculus.util import continuous_domain

from nsim_theory import Law
from nsim_theory.calculus import classical_diff
from nsim_theory.domain import natural_domain, parse_domain
from nsim_theory.errors import LawError
from nsim_theory.parsing import X, parse_law_expression

PI2 = math.pi / 2


@pytest.mark.parametrize("text, lo, hi", [
    ("tan(x)", -PI2, PI2),
    ("1/(4*(1 - x)**2) - 1/4 + x", -math.inf, 1.0),
    ("log(1 + x)", -1.0, math.inf),
    ("sqrt(1 + x) - 1", -1.0, math.inf),
    ("atanh(x)", -1.0, 1.0),
    ("LambertW(x)", -math.exp(-1), math.inf),
    ("x/(1 + x) + x**3", -1.0, math.inf),
    ("Heaviside(x - 1) + x", -math.inf, 1.0),                       # a jump
    ("1/(1 - sin(x)) - 1", -3 * PI2, PI2),                          # a double zero (no sign change)
    ("x/(cos(x) - 1/2)", -math.pi / 3, math.pi / 3),
    ("tan(x) + x*tan(2*x)", -math.pi / 4, math.pi / 4),
    ("Piecewise((x + x**3, x >= 0), (x/(1 - x), True))", -math.inf, math.inf),   # pole in a dead piece
    ("x + sign(x - 1)*(x - 1)**2 - 1", -math.inf, math.inf),         # continuous across the sign switch
    ("x*Abs(x) + x", -math.inf, math.inf),
    ("exp(50*x) - 1", -math.inf, math.inf),
])
def test_natural_domain_of_typed_laws(text, lo, hi):
    d = natural_domain(parse_law_expression(text))
    for got, want in ((d.lo, lo), (d.hi, hi)):
        assert got == want or math.isclose(got, want, rel_tol=1e-15), (text, d)


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(["1/({c} - x)", "log({c} - x)", "sqrt({c} - x)", "1/({c} - x)**2",
                        "atanh(x/{c})", "1/(x + {c})", "log(x + {c})"]),
       st.sampled_from(["1/3", "1/2", "1", "2", "7", "1000", "123456"]))
def test_natural_domain_agrees_with_sympy_continuous_domain(template, c):
    """sympy's continuous_domain (another algorithm) on the laws where it answers intervals."""
    expr = parse_law_expression(template.format(c=c))
    ref = continuous_domain(expr, X, sp.S.Reals)
    comp = next(iv for iv in (ref.args if isinstance(ref, sp.Union) else (ref,)) if iv.contains(0))
    d = natural_domain(expr)
    assert math.isclose(d.lo, float(comp.inf), rel_tol=1e-15) or d.lo == float(comp.inf) == -math.inf
    assert math.isclose(d.hi, float(comp.sup), rel_tol=1e-15) or d.hi == float(comp.sup) == math.inf


def test_law_gets_its_natural_domain_or_checks_a_given_one():
    assert Law("tan(x)").domain == (-1.5707963267948966, 1.5707963267948966)
    assert Law("tan(x)", domain=(-1, 1)).domain == (-1.0, 1.0)
    with pytest.raises(LawError, match="pole"):
        Law("tan(x)", domain=(-1, 2))
    # with_params infers again: tan(mu x) has its pole at pi/(2 mu)
    law = Law("tan(mu*x)/mu", mu=1.0)
    assert math.isclose(law.with_params(mu=2.0).domain[1], PI2 / 2, rel_tol=1e-15)


@pytest.mark.parametrize("text", ["log(x)", "1/x", "x**(3/2) + x", "sqrt(-1)*x + x", "x + 1/(1 - 1)"])
def test_laws_undefined_at_or_beside_zero_are_refused(text):
    with pytest.raises(LawError):
        Law(text)


def test_classical_derivative_has_no_dirac_delta():
    e = parse_law_expression("x*Abs(x) + Heaviside(x - 1)*x + sign(x)*x**3")
    for n in (1, 2, 3):
        assert not classical_diff(e, n).has(sp.DiracDelta)


@pytest.mark.parametrize("text, want", [("-inf,1", (-math.inf, 1.0)), (" -0.5 , 2 ", (-0.5, 2.0))])
def test_parse_domain(text, want):
    assert parse_domain(text) == want


@pytest.mark.parametrize("text", ["1,2", "-1", "a,b", "-1,1,2", "nan,1"])
def test_parse_domain_refuses(text):
    with pytest.raises(LawError):
        parse_domain(text)
