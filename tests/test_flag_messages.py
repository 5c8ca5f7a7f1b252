"""Every status code of the float64 evaluator against a case that triggers it: the flag says
what happened. Each case below got another code on main, whose message was false there:

* ``x/sqrt(2 - x**2)`` at 1e100: BEYOND_KNL ("k_lin beyond sup f~'"), but sup f~' = inf (the
  bound came from float64 samples of the edge kernel, finite down to y = 1e-160); it is ok now;
* ``x + x**3/(1 + x**4)`` on (-3, 3) at 1.2: BEYOND_KNL, but k_lin = 1.81 is reached by k_nl at
  two displacements (the exact route says so: NotInvertibleError);
* ``tan(x)`` at sigma = inf (what 1e400 reads as): BEYOND_RANGE ("beyond sup f"), sup f = inf;
* ``atanh(x/2)`` at 300: NOT_CONVERGED (bisection halving from 1 towards y = 1e-260).
"""

from __future__ import annotations

import numpy as np
import pytest

from nsim_theory.errors import NotInvertibleError
from nsim_theory.exact import feff_exact
from nsim_theory.laws import Law
from nsim_theory.numeric import (BEYOND_KNL, BEYOND_RANGE, NEGATIVE, NOT_A_NUMBER, NOT_INVERTIBLE, OK, OVERFLOW,
                                 SOFTENED, STATUS_MESSAGES, evaluate)

TWO_PREIMAGES = Law("x + x**3/(1 + x**4)", domain=(-3, 3))

CASES = [
    ("cubic", -1.0, NEGATIVE),
    (Law("x + x**3", domain=(-1, 1)), 3.0, BEYOND_RANGE),
    ("atan(x) + x", 0.1, SOFTENED),
    ("linear", 1.0, NOT_INVERTIBLE),
    (TWO_PREIMAGES, 1.2, NOT_INVERTIBLE),
    ("cubic", np.nan, NOT_A_NUMBER),
    ("tan(x)", np.inf, OVERFLOW),
    ("cubic", np.inf, OVERFLOW),
    (Law("x + x**3", domain=(-1, 1)), np.inf, BEYOND_RANGE),
    ("atanh(x/2)", 1e10, OVERFLOW),
    ("wlc", 1e300, OVERFLOW),
    ("x/sqrt(2 - x**2)", 1e100, OK),
    ("atanh(x/2)", 300.0, OK),
]


@pytest.mark.parametrize("law, sigma, code", CASES, ids=[f"{c[0]}@{c[1]:g}" for c in CASES])
def test_status_code(law, sigma, code):
    res = evaluate(law, np.array([sigma]), errors="flag")
    assert int(res.status[0]) == code, STATUS_MESSAGES[int(res.status[0])]


def test_two_preimages_agrees_with_the_exact_route():
    with pytest.raises(NotInvertibleError, match="2 displacements"):
        feff_exact(TWO_PREIMAGES, 1.2, digits=20)


def test_ok_points_beyond_the_old_flags_are_right():
    for law, sigma in (("x/sqrt(2 - x**2)", 1e100), ("atanh(x/2)", 300.0)):
        value = evaluate(law, np.array([sigma])).feff[0]
        truth = float(feff_exact(law, sigma, digits=20).feff)
        assert abs(value - truth) <= 1e-12 * truth


def test_messages_say_what_each_code_means():
    assert "more than one displacement" in STATUS_MESSAGES[NOT_INVERTIBLE]
    assert "float64 range" in STATUS_MESSAGES[OVERFLOW] and "--digits" in STATUS_MESSAGES[OVERFLOW]
    assert "sup f~'" in STATUS_MESSAGES[BEYOND_KNL]
