import math
import pickle

import mpmath
import numpy as np
import pytest
import sympy as sp

from nsim_theory import CATALOG, Law, X, as_law
from nsim_theory.errors import LawError, NotMonotonicError, ParseError
from nsim_theory.parsing import ALLOWED_FUNCTIONS


@pytest.mark.parametrize("name", sorted(CATALOG))
def test_catalog_laws_build_and_agree_across_sides(name):
    law = Law(name)
    assert law.f.subs(X, 0) == 0 or law.branch(1).subs(X, 0) == 0
    assert law.k0 > 0
    lo, hi = law.odd_domain
    xs = np.array([-0.3, -0.01, 0.02, 0.4]) * min(1.0, hi)
    with mpmath.workdps(30):
        for which in ("f", "df", "odd", "dodd", "energy"):
            fast = getattr(law.np, which)(xs)
            exact = [float(getattr(law.mp, which)(mpmath.mpf(float(x)))) for x in xs]
            np.testing.assert_allclose(fast, exact, rtol=1e-12, atol=1e-300, err_msg=which)


@pytest.mark.parametrize("name", sorted(CATALOG))
def test_energy_derivative_is_f_and_odd_part_is_odd(name):
    law = Law(name)
    for side in (1, -1):
        x0 = sp.Rational(side, 7)
        assert abs(float(sp.N(sp.diff(law.energy, X).subs(X, x0) - law.f.subs(X, x0), 30))) < 1e-25
        assert abs(float(sp.N(law.odd.subs(X, -x0) + law.odd.subs(X, x0), 30))) < 1e-25


def test_parameters_are_exact_as_typed_and_required():
    law = Law("exp(mu*x) - 1", mu=0.1)
    assert law.f == sp.exp(X / 10) - 1
    with pytest.raises(LawError, match="mu"):
        Law("exp(mu*x) - 1")
    with pytest.raises(LawError, match="nu"):
        Law("exp(mu*x) - 1", mu=1, nu=2)


def test_polynomial_catalog_takes_any_taylor_coefficients():
    law = Law("polynomial", a2=2, a3=3, a7=0.5)
    assert sp.expand(law.f - (X + X**2 + X**3 + X**7 / 14)) == 0


@pytest.mark.parametrize("expr, error, match", [
    ("x + 1", LawError, "f\\(0\\)"),
    ("x**2 + x**3", LawError, "stiffness"),
    ("-x", LawError, "stiffness"),
    ("x - x**3", NotMonotonicError, "not increasing in tension"),
    ("Piecewise((x + x**2, x >= 0), (2*x, True))", LawError, "jumps"),
    ("x +", ParseError, "malformed"),
    ("__import__('os').system('true')", ParseError, "not an allowed function"),
    ("x.__class__", ParseError, "Attribute"),
    ("(lambda: 0)()", ParseError, "not an allowed function"),
    ("'x'", ParseError, "only numbers"),
    ("", ParseError, "non-empty"),
])
def test_bad_laws_raise_typed_errors(expr, error, match):
    with pytest.raises(error, match=match):
        Law(expr)


@pytest.mark.parametrize("name", sorted(ALLOWED_FUNCTIONS))
def test_a_bare_function_name_is_refused_with_what_to_type(name):
    # "tan" alone used to end in "'tan' is not an expression (got FunctionClass)"
    for text in (name, f"x + {name}"):
        with pytest.raises(ParseError, match=f"names the function '{name}' without calling it.*e\\.g\\. '"):
            Law(text)


def test_injection_is_refused_not_run(tmp_path, monkeypatch):
    marker = tmp_path / "ran"
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ParseError):
        Law(f"__import__('pathlib').Path('{marker}').touch()")
    assert not marker.exists()


def test_compression_softening_is_recorded_not_refused():
    law = Law("x + x**2")
    assert not law.validation.stable
    assert "compression" in law.validation.compression_note
    assert Law("exponential").validation.stable


def test_domain_must_contain_zero_and_is_checked():
    with pytest.raises(LawError, match="domain"):
        Law("x", domain=(0.1, 1))
    # typed without a domain, the worm-like chain gets its natural domain x < 1 (its pole) ...
    assert Law("1/(4*(1 - x)**2) - 1/4 + x").domain == (-math.inf, 1.0)
    # ... and a domain reaching past the pole is refused
    with pytest.raises(LawError, match="domain"):
        Law("1/(4*(1 - x)**2) - 1/4 + x", domain=(-1, 2))
    wlc = Law("wlc")
    assert wlc.domain == (-math.inf, 1.0) and wlc.odd_domain == (-1.0, 1.0)


def test_piecewise_branches_and_sigma_max():
    law = Law("powerlaw_buckling", n=3, fb=2)
    assert law.branch(-1) == X / (1 - X / 2)
    assert law.sigma_max == math.inf
    assert Law("x/(1 + x)", domain=(-0.5, math.inf)).sigma_max == 1.0


def test_laws_pickle_and_compare():
    law = Law("exponential", mu=20)
    again = pickle.loads(pickle.dumps(law))
    assert again == law and hash(again) == hash(law)
    assert law != Law("exponential", mu=21)
    assert float(again.np.f(0.1)) == pytest.approx(math.expm1(2.0))


# ---------------------------------------------------------------- bounded symbolic steps (issue 16)
def test_a_bounded_step_is_cut_off_in_the_main_thread_and_in_others():
    import threading
    import time

    from nsim_theory.forms import bounded

    stop = threading.Event()

    def slow():                         # busy, as sympy is: the main-thread limit counts CPU time
        end = time.monotonic() + 30
        while time.monotonic() < end and not stop.is_set():
            sum(range(1000))
        return 1

    t = time.monotonic()
    got = bounded(slow, seconds=0.2, what="slow step")
    assert got.value is None and "slow step: skipped" in got.note and time.monotonic() - t < 5
    box = {}
    worker = threading.Thread(target=lambda: box.setdefault("got", bounded(slow, seconds=0.2, what="slow step")))
    t = time.monotonic()
    worker.start()
    worker.join(10)
    assert "abandoned in a helper thread" in box["got"].note and time.monotonic() - t < 5
    stop.set()                          # the abandoned step would spin on in the background
    assert bounded(lambda: 1 / 0, what="bad step").note.startswith("bad step: sympy could not")
    assert bounded(lambda: 7, what="fine").value == 7


def test_no_antiderivative_falls_back_to_quadrature_with_a_note():
    from scipy.integrate import quad
    law = Law("x + atan(x)**3")
    assert isinstance(law.energy, sp.Integral)
    assert any("integrated numerically" in n for n in law.notes)
    for x in (0.5, -2.0):
        ref = quad(law.np.f, 0, x, epsabs=0, epsrel=1e-13)[0]
        assert float(law.np.energy(np.array([x]))[0]) == pytest.approx(ref, rel=1e-12)
        assert float(law.mp.energy(x)) == pytest.approx(ref, rel=1e-12)


def test_parameters_stay_symbols_in_the_shared_form():
    """Two laws of one expression share one Form; their numbers differ only where evaluated."""
    a, b = Law("exp(mu*x) - 1", mu=13.629), Law("exp(mu*x) - 1", mu=2.5)
    assert a.numeric_view.form is b.numeric_view.form
    assert a.numeric_view.form.df.has(sp.Symbol("mu", real=True))
    assert a.f == sp.exp(sp.Rational(13629, 1000) * X) - 1          # exact as typed
    assert float(a.np.df(np.array([0.1]))[0]) == pytest.approx(13.629 * math.exp(1.3629), rel=1e-15)
    with mpmath.workdps(60):   # the exact value at the working precision, not the float
        assert abs(a.mp.f(mpmath.mpf(1)) - mpmath.expm1(mpmath.mpf(13629) / 1000)) < mpmath.mpf(10) ** -50


@pytest.mark.parametrize("expr, tension, compression", [
    ("tanh(x)", 1.0, 1.0), ("x/(1+Abs(x))", 1.0, 1.0), ("atan(x)", math.pi / 2, math.pi / 2),
    ("exp(5*x) - 1", math.inf, 1.0), ("1 - exp(-x)", 1.0, math.inf), ("x + x**3", math.inf, math.inf),
])
def test_compression_max_is_the_sup_of_minus_f_checked_far_out_by_mpmath(expr, tension, compression):
    law = as_law(expr)
    assert law.sigma_max == pytest.approx(tension) and law.compression_max == pytest.approx(compression)
    far = -mpmath.mpf(10) ** 6                  # an independent route: the value far out on the x < 0 side
    value = -law.mp.f(far)
    assert (value > 1e6) if math.isinf(compression) else abs(value - compression) < 1e-5


def test_compression_max_of_the_wlc_is_unbounded_at_its_lower_end():
    assert as_law("wlc").compression_max == math.inf
