"""One definition of "F_eff exists" (nsim_theory.existence.FEFF_EXISTS), the same on every route.

The float64 evaluator and the exact route are run on the same generated laws and
stresses: the strategies' NSIM-valid laws, laws whose k_nl dips below k0 before it rises
(F_eff exists at every sigma > 0), and laws whose k_nl rises, falls and rises again (no
F_eff where k_lin is reached twice). Each point must be answered by both or refused by
both with the matching reason, and answered values agree.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nsim_theory import Law
from nsim_theory.errors import DomainError, NotInvertibleError
from nsim_theory.exact import feff_exact
from nsim_theory.existence import FEFF_EXISTS, knl_profile
from nsim_theory.numeric import (BEYOND_KNL, BEYOND_RANGE, LOW_ACCURACY, NEGATIVE, NOT_INVERTIBLE, OK,
                                 SOFTENED, evaluate)
from nsim_theory.strategies import law_from_family, laws

_DOMAIN_CODES = {NEGATIVE, BEYOND_RANGE, SOFTENED, BEYOND_KNL}

# k_nl dips below k0, then rises: buckling in compression faster than the tension branch curves
_DIPS = st.one_of(
    st.tuples(st.sampled_from([1.5, 2.0, 3.0]), st.sampled_from([0.25, 0.5])).filter(
        lambda t: t[1] < 2 / (t[0] - 1)).map(
        lambda t: law_from_family("powerlaw_buckling", k0=1.0, n=t[0], fb=t[1])),
    st.just("Piecewise((x + x**3, x >= 0), (x/(1 - x), True))").map(Law),
)
# k_nl rises, falls and rises again (an odd polynomial, so F_eff = sigma where it exists)
_WIGGLES = st.sampled_from([
    "x + 2*x**3/3 - 3*x**5/10 + 3*x**7/70",
    "x + x**3 - 3*x**5/5 + 4*x**7/35",
]).map(Law)

all_laws = st.one_of(laws(), _DIPS, _WIGGLES)


def _outcome(law: Law, sigma: float):
    """('ok', value) | ('domain', None) | ('not invertible', None) from the exact route."""
    try:
        return "ok", float(feff_exact(law, repr(sigma), 20).feff)
    except NotInvertibleError:
        return "not invertible", None
    except DomainError:
        return "domain", None


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(all_laws, st.lists(st.floats(-10, 6), min_size=1, max_size=4))
def test_float64_and_exact_agree_on_where_feff_exists(law, exps):
    top = law.sigma_max
    sig = np.array(sorted({min(10.0 ** e, top * 0.999) for e in exps}))
    r = evaluate(law, sig, errors="flag", estimate_error=True)
    for i, s in enumerate(sig):
        kind, value = _outcome(law, float(s))
        code = int(r.status[i])
        where = (law, float(s), kind, code, r.message)
        if kind == "ok":
            assert code in (OK, LOW_ACCURACY), where
            if code == OK:
                assert math.isclose(r.feff[i], value, rel_tol=1e-10), (*where, r.feff[i], value)
        elif kind == "not invertible":
            assert code == NOT_INVERTIBLE, where
        else:
            assert code in _DOMAIN_CODES, where


def test_a_dip_below_k0_does_not_stop_feff():
    """The issue's example: k_nl dips below k0, then rises; F_eff exists at every sigma > 0."""
    law = Law("Piecewise((x + x**3, x >= 0), (x/(1 - x), True))")
    assert not knl_profile(law).monotonic
    p = feff_exact(law, "1", 30)
    r = evaluate(law, np.array([1e-6, 1.0]), errors="raise")
    assert math.isclose(float(p.feff), r.feff[1], rel_tol=1e-12)
    assert abs(float(p.feff) - 1.4533539493943) < 1e-12
    # F_eff does not tend to 0: the preimage of k_lin -> k0+ is where k_nl regains k0
    assert r.feff[0] > 0.38


def test_a_stiffness_reached_twice_has_no_feff():
    law = Law("x + 2*x**3/3 - 3*x**5/10 + 3*x**7/70")
    with pytest.raises(NotInvertibleError, match="3 displacements"):
        feff_exact(law, "1", 20)
    r = evaluate(law, np.array([0.1, 1.0, 10.0]), errors="flag")
    assert list(r.status) == [OK, NOT_INVERTIBLE, OK]
    assert np.allclose(r.feff[[0, 2]], [0.1, 10.0], rtol=1e-13)


def test_the_definition_is_published():
    assert "exactly one solution" in FEFF_EXISTS
