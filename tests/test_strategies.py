"""The public hypothesis strategies: valid laws are valid, invalid ones fail as tagged, bad calls fail now."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, find, given, settings
from hypothesis import strategies as st
from hypothesis.errors import InvalidArgument

from nsim_theory import Law
from nsim_theory.numeric import OK, evaluate
from nsim_theory.strategies import FAMILIES, InvalidLaw, invalid_laws, law_from_family, laws, stresses

FAST = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FAST
@given(laws(), st.data())
def test_generated_laws_have_an_effective_force_everywhere(law, data):
    assert isinstance(law, Law)
    sigma = np.array(data.draw(st.lists(stresses(law), min_size=1, max_size=5)))
    res = evaluate(law, sigma, errors="flag")
    assert np.all(res.status == OK), res.message
    assert np.all(res.feff > 0)
    assert np.all(res.k_lin >= law.k0)      # k0 + a3 gamma^2 can round to k0


@pytest.mark.parametrize("family", list(FAMILIES))
def test_every_family_is_drawn_and_cached(family):
    law = laws(families=[family]).example()
    assert law.name.startswith(family)
    # the same parameters give the same object (construction is cached)
    params = dict(law.params)
    assert law_from_family(family, **params) is law_from_family(family, **params)


def test_fixed_values_and_strategies_are_both_accepted():
    law = laws(families=["exponential"], mu=5.0, k0=2).example()
    assert law.params["mu"] == 5.0 and law.params["k0"] == 2.0
    law = laws(families=["wlc"], L=st.just(3.0)).example()
    assert law.domain == (-math.inf, 3.0)


@pytest.mark.parametrize("call, fix", [
    (lambda: laws(families=["nope"]), "choose one or more of"),
    (lambda: laws(families="wlc"), "pass a list"),
    (lambda: laws(families=[]), "must not be empty"),
    (lambda: laws(mu=-1.0), "mu > 0"),
    (lambda: laws(n=1), "n > 1"),
    (lambda: laws(a2=-0.5), "a2 >= 0"),
    (lambda: laws(k0="1"), "pass a number or a hypothesis strategy"),
    (lambda: laws(a3=float("nan")), "out of range"),
    (lambda: laws(n=1.1, fb=100.0), "does not rise everywhere"),
    (lambda: laws(n=3.0, fb=0.5), "fb must be >= 2/"),
    (lambda: stresses(Law("cubic"), min_value=0.0), "allow_zero=True"),
    (lambda: stresses(Law("cubic"), min_value=10.0, max_value=1.0), "must be below"),
    (lambda: stresses(Law("x + x**3/3", domain=(-1, 1)), min_value=2.0), "sup f"),
])
def test_bad_calls_fail_eagerly_and_say_how_to_fix(call, fix):
    with pytest.raises(InvalidArgument, match=fix.replace("(", r"\(")):
        call()


@pytest.mark.parametrize("n", [1.05, 1.1, 1.2, 1.5, 2.0, 3.0])
def test_the_buckling_condition_is_where_knl_profile_finds_k_nl_rising(n):
    """buckling_knl_rises (closed form) against the monotone pieces found by sampling f~''."""
    from nsim_theory.existence import knl_profile
    from nsim_theory.strategies import buckling_knl_rises
    for fb in np.geomspace(2 / (n - 1) * 1.001, 2000.0, 9):
        x = ((2 - n) * fb - 3) / (n + 1)
        if x > 0 and abs((n - 1) * (1 + x) ** (n - 2) * (fb + x) ** 3 / (2 * fb * fb) - 1) < 1e-2:
            continue        # at the boundary the 40-per-decade grid cannot tell
        law = law_from_family("powerlaw_buckling", k0=1.0, n=float(n), fb=float(fb))
        assert buckling_knl_rises(n, fb) == knl_profile(law).monotonic, (n, fb)
    assert not buckling_knl_rises(n, 2 / (n - 1) * 0.99)


@settings(max_examples=40, deadline=None)
@given(invalid_laws())
def test_every_invalid_law_raises_its_tagged_error(case: InvalidLaw):
    if case.stage == "construct":
        with pytest.raises(case.error):
            case.make()
    else:
        law = case.make()
        with pytest.raises(case.error):
            evaluate(law, [case.sigma])
        # and with errors="flag" the same point is flagged, not NaN-and-silent
        res = evaluate(law, [case.sigma], errors="flag")
        assert res.status[0] != OK and np.isnan(res.feff[0])


@pytest.mark.parametrize("kind", ["LawError", "NotMonotonicError", "ParseError", "NotInvertibleError",
                                  "DomainError"])
def test_invalid_laws_cover_every_error_kind(kind):
    # hypothesis.find searches the strategy for a case of this kind (NoSuchExample if there is none)
    case = find(invalid_laws(), lambda c: c.error.__name__ == kind,
                settings=settings(max_examples=2000, database=None, phases=[Phase.generate]))
    assert case.error.__name__ == kind


@settings(max_examples=30, deadline=None)
@given(st.data())
def test_stresses_stay_inside_bounds_and_range(data):
    law = Law("x + x**3/3", domain=(-1, 1))   # sup f = 4/3
    s = data.draw(stresses(law, min_value=1e-6, max_value=10.0))
    assert 1e-6 <= s < 4 / 3
    z = data.draw(stresses(law, allow_zero=True))
    assert 0 <= z < 4 / 3
