"""Fuzz: random expression trees of the parser's whitelist, typed as a user would type them.

Every law string the parser accepts must build, evaluate, or be refused with a typed
error (an NsimError); never another exception (a NameError from a lambdified DiracDelta,
a TypeError from a complex value, ...). Where both the float64 route and the exact route
answer, they agree.

Each law is ``x + c*(T(x) - T(0))`` for a random tree T, so f(0) = 0 holds whenever T(0)
is defined and most draws get past the first check into the evaluators. Each example runs
under an alarm (a hang is a failure, not a slow test).
"""

from __future__ import annotations

import math
import signal
from contextlib import contextmanager

import mpmath
import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nsim_theory.errors import DomainError, LawError, NsimError
from nsim_theory.exact import feff_exact
from nsim_theory.laws import Law
from nsim_theory.numeric import BEYOND_KNL, OK, evaluate
from nsim_theory.parsing import ALLOWED_FUNCTIONS, X

EXAMPLE_SECONDS = 25
_UNARY = ["exp", "log", "sqrt", "sinh", "cosh", "tanh", "asinh", "acosh", "atanh", "sin", "cos", "tan",
          "atan", "Abs", "sign", "Heaviside", "LambertW"]
_BINARY = ["+", "-", "*", "/", "Min", "Max"]
_LEAVES = ["x", "x", "1", "2", "1/2", "3"]
assert set(_UNARY) | {"Min", "Max", "Piecewise"} <= set(ALLOWED_FUNCTIONS)


def _render(tree, var: str) -> str:
    kind = tree[0]
    if kind == "leaf":
        return var if tree[1] == "x" else tree[1]
    if kind == "un":
        return f"{tree[1]}({_render(tree[2], var)})"
    if kind == "pow":
        return f"({_render(tree[1], var)})**({tree[2]})"
    if kind == "pw":
        a, b = _render(tree[1], var), _render(tree[2], var)
        return f"Piecewise(({a}, {var} >= {tree[3]}), ({b}, True))"
    op, a, b = tree[1], _render(tree[2], var), _render(tree[3], var)
    if op in ("Min", "Max"):
        return f"{op}({a}, {b})"
    return f"({a}) {op} ({b})"


def _extend(children):
    return st.one_of(
        st.tuples(st.just("un"), st.sampled_from(_UNARY), children),
        st.tuples(st.just("bin"), st.sampled_from(_BINARY), children, children),
        st.tuples(st.just("pow"), children, st.sampled_from(["2", "3", "-1", "1/2", "3/2", "-2"])),
        st.tuples(st.just("pw"), children, children, st.sampled_from(["0", "1", "-1/2"])),
    )


trees = st.recursive(st.tuples(st.just("leaf"), st.sampled_from(_LEAVES)), _extend, max_leaves=5)


@contextmanager
def _alarm(seconds: int):
    if not hasattr(signal, "SIGALRM"):
        yield
        return

    def fail(signum, frame):
        raise TimeoutError(f"one fuzz example took more than {seconds} s")
    old = signal.signal(signal.SIGALRM, fail)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


SIGMAS = np.array([1e-30, 1e-6, 0.5, 3.0, 1e4])


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(trees, st.sampled_from(["1", "1/3", "2"]))
def test_every_accepted_expression_evaluates_or_is_refused_with_a_typed_error(tree, c):
    text = f"x + {c}*(({_render(tree, 'x')}) - ({_render(tree, '0')}))"
    with _alarm(EXAMPLE_SECONDS):
        try:
            law = Law(text)
        except NsimError:
            return
        try:
            res = evaluate(law, SIGMAS, errors="flag", estimate_error=True)
        except NsimError:
            res = None
        for i, s in enumerate(SIGMAS[1:4], start=1):
            try:
                p = feff_exact(law, repr(float(s)), 16)
            except NsimError:
                continue
            with mpmath.workdps(20):
                assert mpmath.isfinite(p.feff) and p.feff >= 0, (text, s, p)
            if res is not None and res.status[i] == OK:
                ref = float(p.feff)
                assert math.isclose(res.feff[i], ref, rel_tol=1e-9, abs_tol=1e-300), (text, s, res.feff[i], ref)


def _bisect(g, top) -> mpmath.mpf:
    """The root of the increasing ``g`` on (0, top), by 400 halvings (to 1e-120 of ``top``)."""
    lo, hi = mpmath.mpf(0), top
    for _ in range(400):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if g(mid) < 0 else (lo, mid)
    return (lo + hi) / 2


def _feff_by_bisection(f, df, sigma, top) -> mpmath.mpf:
    """F_eff from its defining equations, each solved by bisection in mpmath at 130 digits:
    f(gamma) = sigma, k_lin = f'(gamma), (f'(x) + f'(-x))/2 = k_lin, F_eff = (f(x) - f(-x))/2.
    ``f`` and ``df`` are written by hand (not the law's compiled callables), ``top`` bounds both roots."""
    with mpmath.workdps(130):
        sigma = mpmath.mpf(sigma)
        gamma = _bisect(lambda x: f(x) - sigma, top)
        k_lin = df(gamma)
        x_eff = _bisect(lambda x: (df(x) + df(-x)) / 2 - k_lin, top)
        return (f(x_eff) - f(-x_eff)) / 2


_HALF_PI = mpmath.pi / 2
#: f and f' written out, and the exact F_eff where it is known in closed form (None: by findroot)
_HARD = {
    "x*Abs(x) + x": (lambda x: x * abs(x) + x, lambda x: 2 * abs(x) + 1, lambda s: s),          # odd: F = sigma
    # f~ = x + x^2/2, so k_nl = 1 + x = 1 + 2 gamma gives x_eff = 2 gamma and F_eff = 2 (gamma + gamma^2) = 2 sigma
    "x + Heaviside(x)*x**2": (lambda x: x + (x * x if x > 0 else 0), lambda x: 1 + (2 * x if x > 0 else 0),
                              lambda s: 2 * s),
    "tan(x)": (mpmath.tan, lambda x: mpmath.sec(x) ** 2, lambda s: s),                           # odd
    "1/(4*(1 - x)**2) - 1/4 + x": (lambda x: 1 / (4 * (1 - x) ** 2) - mpmath.mpf(1) / 4 + x,
                                   lambda x: 1 / (2 * (1 - x) ** 3) + 1, None),
}


@pytest.mark.parametrize("text", sorted(_HARD))
def test_known_hard_expressions_answer(text):
    """A DiracDelta in f'' (Abs, Heaviside), a pole at pi/2 (tan: its natural domain) and the
    worm-like chain typed out, against F_eff from the defining equations."""
    f, df, closed = _HARD[text]
    res = evaluate(Law(text), SIGMAS, errors="flag")
    top = _HALF_PI if text == "tan(x)" else mpmath.mpf(1) if "(1 - x)" in text else mpmath.mpf(200)
    assert np.all(res.status == OK), res.status
    for s, got in zip(SIGMAS, res.feff):
        with mpmath.workdps(130):
            truth = _feff_by_bisection(f, df, repr(float(s)), top - mpmath.mpf(10) ** -110)
            if closed is not None:
                assert mpmath.almosteq(truth, closed(mpmath.mpf(repr(float(s)))), 1e-40), (text, s, truth)
        assert got == pytest.approx(float(truth), rel=1e-12), (text, s)


@pytest.mark.parametrize("text, why", [
    ("x + sign(x)*x**3", "f = x + |x|^3: its odd part is x, k_nl = 1"),
    # f~ = x/2 up to x = 1, then x - 1/2: f' = 1/2 = k0 for sigma < 1/2 and 3/2 > sup k_nl = 1 beyond
    ("x + Abs(x - 1)/2 - 1/2", "k_lin is k0 or beyond every k_nl"),
])
def test_known_hard_expressions_without_an_answer_answer_none(text, why):
    law = Law(text)
    res = evaluate(law, SIGMAS, errors="flag")
    assert np.all(res.status != OK) and np.all(np.isnan(res.feff)), (why, res.status)
    with mpmath.workdps(30):
        for x in (mpmath.mpf("0.25"), mpmath.mpf(3)):
            fx, fm = (mpmath.mpf(float(law.f.subs(X, v))) for v in (sp.Rational(str(x)), -sp.Rational(str(x))))
            k = (fx - fm) / (2 * x)
            assert k == (1 if "sign" in text else mpmath.mpf(1) / 2 if x < 1 else (x - mpmath.mpf(1) / 2) / x)


def test_a_stiffness_beyond_a_bounded_knl_is_an_error_not_a_hang():
    """Found by the fuzz: the exact route hunted a bracket up to x = 2^(2^40) (one mpmath exp(-x)
    there takes minutes) for ``x + Min(exp(x), Piecewise((x, x >= 1), (1, True))) - 1``, whose k_nl
    jumps at x = 1 and stays below 1.68. That law switches at x = 0 itself (f'(0+) = 1, f'(0-) = 2)
    and is now refused when built; the same shape with a valid k0 (k_nl = 1 + 3x^2 up to 4, then
    4.5 for ever) is refused per point as beyond sup f~', by both routes, in no time."""
    with pytest.raises(LawError, match="f' jumps at x = 0"):
        Law("x + Min(exp(x), Piecewise((x, x >= 1), (1, True))) - 1")
    law = Law("Piecewise((-2 + 4*(x + 1), x < -1), (x + x**3, x < 1), (2 + 5*(x - 1), True))")
    with _alarm(EXAMPLE_SECONDS):
        with pytest.raises(DomainError, match="beyond the range of k_nl"):
            feff_exact(law, 3, 16)
        res = evaluate(law, np.array([3.0]), errors="flag")
        assert res.status[0] == BEYOND_KNL
