import mpmath
import pytest

from nsim_theory import Law, effective_force
from nsim_theory.errors import DomainError, NotInvertibleError
from nsim_theory.exact import feff_exact


def _hand_exponential(sigma: str, mu: int = 50):
    """Independent path: mpmath.findroot (secant) on each map of exp(mu x) - 1, at 60 digits."""
    with mpmath.workdps(60):
        s = mpmath.mpf(sigma)
        gamma = mpmath.findroot(lambda g: mpmath.expm1(mu * g) - s, mpmath.log1p(s) / mu * 1.01)
        k = mu * mpmath.exp(mu * gamma)
        x = mpmath.findroot(lambda x: mu * mpmath.cosh(mu * x) - k, mpmath.acosh(k / mu) / mu * 1.01)
        return +mpmath.sinh(mu * x), +mpmath.sqrt(s * (s + 2))


@pytest.mark.parametrize("sigma", ["1e-12", "1e-6", "1", "1e4", "1e8"])
def test_exponential_against_independent_root_finding_and_closed_form(sigma):
    p = feff_exact(Law("exponential", mu=50), sigma, 30)
    by_roots, closed = _hand_exponential(sigma)
    with mpmath.workdps(60):
        assert abs(p.feff - closed) / closed < mpmath.mpf("1e-29")
        assert abs(p.feff - by_roots) / by_roots < mpmath.mpf("1e-29")


def test_precision_is_raised_to_pay_for_weak_regime_cancellation():
    p = feff_exact("exponential", "1e-12", 25)
    assert p.working_dps > 25 + 12
    q = feff_exact("exponential", "1", 25)
    assert q.working_dps < p.working_dps


def test_effective_force_digits_returns_mpf():
    v = effective_force("exponential", "1", digits=40)
    with mpmath.workdps(45):
        assert abs(v - mpmath.sqrt(3)) < mpmath.mpf("1e-39")
    assert len(effective_force("exponential", ["1", "2"], digits=20)) == 2


@pytest.mark.parametrize("law, sigma, error, match", [
    ("exponential", "-1", DomainError, ">= 0"),
    ("x + x**2/2", "0.5", NotInvertibleError, "linear"),
    ("polynomial", "0.1", None, None),
])
def test_exact_errors(law, sigma, error, match):
    law = Law(law) if law != "polynomial" else Law("polynomial", a2=-1, a3=3)
    if error is None:  # a2 < 0: the law softens in tension, k_lin < k0
        error, match = DomainError, "k0"
    with pytest.raises(error, match=match):
        feff_exact(law, sigma, 20)


def test_stress_beyond_the_range_of_f():
    law = Law("x/(1 + x) + x**3", domain=(-0.5, 10))
    top = law.sigma_max
    with pytest.raises(DomainError, match="beyond"):
        feff_exact(law, top * 1.01, 20)


@pytest.mark.parametrize("sigma", ["1e-300", "1e-100"])
def test_tiny_stresses_pay_for_the_cancellation_inside_f(sigma):
    # exp(50x) - 1 at x ~ sigma/50 cancels ~log10(1/sigma) digits; the result must not
    p = feff_exact("exponential", sigma, 30)
    with mpmath.workdps(p.working_dps + 10):
        s = mpmath.mpf(sigma)
        ref = mpmath.sqrt(s * (s + 2))
        assert abs(p.feff / ref - 1) < mpmath.mpf("1e-29")


def test_piecewise_law_with_a_linear_branch_is_accepted():
    law = Law("Piecewise((x + x**3, x >= 0), (x, True))")
    assert law.validation.stable
    assert feff_exact(law, "1", 20).feff > 1
