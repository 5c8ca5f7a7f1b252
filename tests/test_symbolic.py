import random

import mpmath
import pytest
import sympy as sp

from nsim_theory import Law
from nsim_theory.errors import DomainError, NotInvertibleError
from nsim_theory.exact import feff_exact
from nsim_theory.symbolic import SIGMA, closed_form, strong_regime, weak_series

A = {n: sp.Symbol(f"a{n}", real=True) for n in range(2, 12)}
A[2], A[3] = sp.Symbol("a2", positive=True), sp.Symbol("a3", positive=True)


@pytest.fixture(scope="module")
def general_terms():
    return weak_series(None, sp.Rational(5, 2))


def _coefficient_sets(n=20, seed=20261213):
    rng = random.Random(seed)
    for _ in range(n):
        yield {"a2": round(rng.uniform(0.2, 3), 3), "a3": round(rng.uniform(0.2, 3), 3),
               "a4": round(rng.uniform(-2, 2), 3), "a5": round(rng.uniform(-2, 2), 3)}


@pytest.mark.parametrize("coeffs", list(_coefficient_sets()), ids=lambda c: ",".join(f"{v}" for v in c.values()))
def test_general_series_through_five_halves_matches_mpmath(general_terms, coeffs):
    """Each coefficient c_j is recovered from 90-digit root finding as (F - partial sum)/sigma^j."""
    law = Law("polynomial", **coeffs, domain=(-0.05, 0.05))
    subs = {A[int(k[1:])]: sp.Rational(str(v)) for k, v in coeffs.items()}
    subs.update({A[n]: 0 for n in range(6, 12)})
    assert [t.power for t in general_terms] == [sp.Rational(1, 2), sp.Rational(3, 2), sp.Rational(5, 2)]
    sigma = "1e-16"
    with mpmath.workdps(100):
        F = feff_exact(law, sigma, 90).feff
        s = mpmath.mpf(sigma)
        partial = mpmath.mpf(0)
        for term in general_terms:
            c = mpmath.mpf(str(sp.N(term.coefficient.subs(subs), 60)))
            estimate = (F - partial) / mpmath.power(s, mpmath.mpf(term.power.p) / term.power.q)
            # the next term is O(sigma^(1/2)) = 1e-8 relative to this one
            assert abs(estimate - c) <= 1e-6 * max(1, abs(c)), (term, estimate, c)
            partial += c * mpmath.power(s, mpmath.mpf(term.power.p) / term.power.q)


def test_general_series_leading_term_is_not_the_printed_sqrt_sigma(general_terms):
    assert sp.simplify(general_terms[0].coefficient - sp.sqrt(A[2] / A[3])) == 0


@pytest.mark.parametrize("name, params", [("exponential", {"mu": 7}), ("wlc", {}),
                                          ("powerlaw_buckling", {"n": 2.5, "fb": 2}), ("quintic", {})])
def test_concrete_series_matches_mpmath(name, params):
    law = Law(name, **params)
    terms = weak_series(law, 2)
    errors = []
    with mpmath.workdps(60):
        for sigma in ("1e-8", "1e-10"):
            s = mpmath.mpf(sigma)
            F = feff_exact(law, sigma, 50).feff
            approx = sum(mpmath.mpf(str(sp.N(t.coefficient, 50))) * mpmath.power(s, mpmath.mpf(t.power.p) / t.power.q)
                         for t in terms)
            errors.append(abs(F - approx) / F)
    # a series through sigma^2 leaves a relative error of order sigma^(3/2) or smaller
    assert errors[0] < 1e-10
    assert errors[1] < 1e-3 * errors[0]


def test_leading_exponent_is_computed_not_assumed():
    law = Law("x + x**2/2 + x**5/5")
    lead = weak_series(law, 1)[0]
    assert lead.power == sp.Rational(1, 4)
    # independently: the log-slope and prefactor of F_eff from mpmath root finding
    with mpmath.workdps(40):
        s1, s2 = mpmath.mpf("1e-24"), mpmath.mpf("1e-28")
        f1, f2 = feff_exact(law, s1, 30).feff, feff_exact(law, s2, 30).feff
        assert abs(mpmath.log(f1 / f2) / mpmath.log(s1 / s2) - mpmath.mpf(1) / 4) < 1e-5
        assert abs(f2 / s2 ** mpmath.mpf(0.25) / mpmath.mpf(str(sp.N(lead.coefficient, 30))) - 1) < 1e-5
    terms = weak_series(Law("cubic"), 3)
    assert [(t.power, t.coefficient) for t in terms] == [(1, 1)]  # odd law: F_eff = sigma exactly


def test_series_errors():
    with pytest.raises(NotInvertibleError):
        weak_series(Law("x + x**2/2"), 2)
    with pytest.raises(DomainError, match="softens"):
        weak_series(Law("polynomial", a2=-1, a3=2), 2)


def test_exponential_closed_form_is_sqrt_sigma_sigma_plus_2():
    feff = closed_form(Law("exponential", mu=50))
    for s in (sp.Rational(1, 1000), sp.Rational(7, 3), sp.Integer(10**6)):
        exact = sp.sqrt(s * (s + 2))
        assert abs(sp.N((feff.subs(SIGMA, s) - exact) / exact, 40)) < 1e-35
    assert closed_form(Law("quintic")) is None


@pytest.mark.parametrize("name, c, alpha, b", [
    ("exponential", 0, 1, 1), ("wlc", 0, sp.Rational(2, 3), sp.Rational(1, 2) ** sp.Rational(1, 3)),
    ("powerlaw_buckling", 0, sp.Rational(3, 2), sp.sqrt(2)), ("quintic", 1, sp.Rational(5, 4), 1),
])
def test_strong_regime_against_large_stress_numerics(name, c, alpha, b):
    st = strong_regime(Law(name))
    assert sp.simplify(st.c - c) == 0 and sp.simplify(st.alpha - alpha) == 0 and sp.simplify(st.b - b) == 0
    ratio = feff_exact(Law(name), "1e10", 20).ratio
    assert abs(float(ratio) - float(b)) < 1e-3


def test_strong_regime_without_divergence_says_so():
    st = strong_regime(Law("linear"))
    assert not st.stiffness_diverges and st.alpha is sp.nan and st.notes


def test_probe_softening_law_has_no_weak_series_but_feff_on_the_rising_branch():
    """k_nl dips below k0 first: every k_lin > k0 has one preimage on the rising branch, so F_eff
    exists (nsim_theory.existence) but tends to a constant, not 0 -- no weak-regime series."""
    law = Law("powerlaw_buckling", n=2.5, fb=0.5)  # compression softens faster than tension stiffens
    with pytest.raises(NotInvertibleError, match="no weak-regime series"):
        weak_series(law, 2)
    from nsim_theory.numeric import evaluate
    for s in ("1e-6", "0.1", "10"):
        exact = feff_exact(law, s, 20)
        fast = evaluate(law, float(s), errors="raise")
        assert abs(float(fast.feff) / float(exact.feff) - 1) < 1e-13
    assert float(feff_exact(law, "1e-6", 20).feff) > 0.3      # F_eff -> 0.405..., not 0


def test_kink_at_zero_gives_a_linear_weak_regime():
    # f'' jumps at 0, so k_nl - k0 is linear in x and F_eff starts linearly in sigma
    terms = weak_series(Law("powerlaw_buckling", n=2.5, fb=2), 2)
    assert terms[0].power == 1


def test_closed_form_S_and_S_odd_match_root_finding():
    from nsim_theory.claims._tools import S as _S
    from nsim_theory.symbolic import K
    law = Law("exponential", mu=50)
    st = strong_regime(law)
    with mpmath.workdps(30):
        for k in ("60", "1e4", "1e9"):
            kk = mpmath.mpf(k)
            for expr, odd in ((st.S, False), (st.S_odd, True)):
                closed = mpmath.mpf(str(sp.N(expr.subs(K, sp.Float(k, 40)), 35)))
                assert abs(closed - _S(law, kk, odd=odd)[0]) <= 1e-20 * abs(closed)


def test_closed_form_is_none_with_a_reason_where_sympy_solve_has_no_algorithm():
    from nsim_theory.symbolic import closed_chain
    cf = closed_chain(Law("log_stiffening"))
    assert cf.feff is None and "cannot invert" in cf.note


def test_time_limit_cannot_be_swallowed_by_an_except_exception():
    """sympy wraps much of its work in ``except Exception``; the limit (CPU time) must still end
    the call."""
    import time as _time

    from nsim_theory.symbolic import _time_limit

    def swallowing_loop():
        end = _time.monotonic() + 20
        while _time.monotonic() < end:
            try:
                sum(i * i for i in range(2000))          # busy, as sympy is
            except Exception:          # what sympy does in places
                pass

    t0 = _time.monotonic()
    with pytest.raises(TimeoutError):
        with _time_limit(0.2):
            swallowing_loop()
    assert _time.monotonic() - t0 < 5


def test_time_limits_count_cpu_time_not_the_wall_clock():
    """A step that waits (a loaded machine: the process gets no CPU) is not cut off; one that
    computes is. The limits were wall-clock: at a nice-10 share beside two heavy jobs a 2 s
    limit cut off the 0.4 s closed form of S~(k) and ``nsim verify`` crashed."""
    import time as _time

    from nsim_theory.forms import bounded
    from nsim_theory.symbolic import _time_limit
    with _time_limit(0.2):
        _time.sleep(0.5)                                  # 0.5 s of wall clock, ~0 s of CPU
    assert bounded(lambda: (_time.sleep(0.5), 7)[1], seconds=0.2, what="waiting").value == 7
    spin = lambda: [sum(range(10_000)) for _ in range(10**6)]
    assert bounded(spin, seconds=0.2, what="spinning").note.endswith("skipped after 0.2 s CPU")


def test_an_alarm_dropped_in_a_destructor_never_reaches_the_unraisable_hook(monkeypatch):
    """An alarm that fires inside ``__del__`` is dropped by Python and handed to
    ``sys.unraisablehook``; pytest's hook, handed one, was interrupted by the next alarm and
    failed a test in CI. The alarm keeps its own out of the hook; other errors still reach it."""
    import gc
    import sys

    from nsim_theory.forms import OutOfTime, cpu_alarm
    seen = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: seen.append(type(u.exc_value)))

    class Dropping:
        def __init__(self, exc):
            self.exc = exc

        def __del__(self):
            raise self.exc

    with cpu_alarm(60.0):
        Dropping(OutOfTime())
        Dropping(ValueError("a real one"))
        gc.collect()
    assert seen == [ValueError]
    Dropping(OutOfTime())                  # outside an alarm it is not ours to hide
    gc.collect()
    assert seen == [ValueError, OutOfTime]
