"""k_nl jumps at kinks of f (Piecewise, Min, Max, Abs away from 0): every route answers the same.

The right answer is worked out by a route that shares nothing with the library's: the law's
own expression lambdified in mpmath, derivatives by mpmath.diff (finite differences), the
prestrain by mpmath.findroot, and the preimages of k_lin by a dense scan of
k_nl(x) = (f'(x) + f'(-x))/2 - k_lin, each sign change refined by findroot and kept only
where the residual vanishes (a sign change across a jump of k_nl is no root). No profile, no
kink finder, no bracketing of our own. The library (float64 ``evaluate``, exact
``feff_exact``) and ``nsim feff`` must give that answer or the matching typed refusal.
"""

from __future__ import annotations

import json
import math

import mpmath
import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nsim_theory import Law
from nsim_theory.cli import main
from nsim_theory.errors import DomainError, LawError, NotInvertibleError, NsimError
from nsim_theory.exact import feff_exact
from nsim_theory.existence import FEFF_EXISTS, knl_profile
from nsim_theory.kinks import odd_kinks
from nsim_theory.numeric import (BEYOND_KNL, BEYOND_RANGE, IN_JUMP, LOW_ACCURACY, NEGATIVE, NOT_INVERTIBLE, OK,
                                 SOFTENED, STATUS_MESSAGES, evaluate)
from nsim_theory.parsing import X
from nsim_theory.strategies import kink_laws


# ---------------------------------------------------------------------------- the independent route
def _reference(law: Law, sigma: float, dps: int = 30):
    """('ok', F_eff) | ('softened',) | ('jump',) | ('beyond',) | ('twice',) by findroot and a scan."""
    f = sp.lambdify(X, law.f, modules="mpmath")
    with mpmath.workdps(dps):
        s = mpmath.mpf(sigma)
        hi = mpmath.mpf(1)
        while f(hi) < s:
            hi *= 2
        gamma = mpmath.findroot(lambda x: f(x) - s, (hi / 2 if f(hi / 2) < s else 0, hi), solver="anderson")
        df = lambda x: mpmath.diff(f, x)  # noqa: E731
        k0, k_lin = df(0), df(gamma)
        if k_lin <= k0:
            return ("softened",)
        resid = lambda x: (df(x) + df(-x)) / 2 - k_lin  # noqa: E731
        top = 10 * max(gamma, 1)
        while resid(top) < 0 and top < 1e6:     # out to where k_nl passes k_lin (or far)
            top *= 4
        decades = int(mpmath.ceil(mpmath.log10(top))) + 6      # 60 points a decade from 1e-6 to top
        xs = sorted(set([top * mpmath.mpf(i) / 2000 for i in range(1, 2001)]
                        + [mpmath.mpf(10) ** (-6 + mpmath.mpf(e) / 60) for e in range(60 * decades)
                           if mpmath.mpf(10) ** (-6 + mpmath.mpf(e) / 60) < top]))
        rs = [resid(x) for x in xs]
        roots, crossings = [], 0
        for (a, ra), (b, rb) in zip(zip(xs, rs), zip(xs[1:], rs[1:])):
            if (ra > 0) == (rb > 0):
                continue
            crossings += 1
            try:
                r = mpmath.findroot(resid, (a, b), solver="anderson")
            except (ValueError, ZeroDivisionError):
                continue
            if a <= r <= b and abs(resid(r)) <= mpmath.mpf(10) ** -12 * k_lin:
                roots.append(r)
        if len(roots) == 1:
            r = roots[0]
            return ("ok", float((f(r) - f(-r)) / 2))
        if roots:
            return ("twice",)
        return ("jump",) if crossings else ("beyond",)


_CODES = {"softened": {SOFTENED}, "jump": {IN_JUMP}, "beyond": {BEYOND_KNL}, "twice": {NOT_INVERTIBLE}}


def _exact_kind(law: Law, sigma: float):
    try:
        return ("ok", float(feff_exact(law, repr(sigma), 20).feff))
    except NotInvertibleError:
        return ("twice",)
    except DomainError as exc:
        text = str(exc)
        return (("jump",) if "inside the jump" in text else ("softened",) if "softens" in text
                else ("beyond",) if "beyond the range of k_nl" in text else ("domain", text))


# ---------------------------------------------------------------------------- worked examples
# (law, sigma, what the independent route finds); by hand in the comments
EXAMPLES = [
    # f' jumps from 6 to 10 at x = 1: k_nl rises to 4, jumps to 6 (f'(-1) = 2); k_lin in (4, 6) has no preimage
    ("Piecewise((x + x**2 + x**3, x < 1), (10*x - 7, True))", [0.3, 1.0, 1.9, 2.1, 3.5, 10.0],
     ["ok", "ok", "jump", "jump", "ok", "ok"]),
    # Min switches at x = 1 (x^2 = x^3): k_nl rises to 4, drops to 3.5: k_lin in (3.5, 4) is reached twice
    ("Min(x + x**3, x + x**2)", [0.3, 1.9, 2.1, 3.0, 10.0], ["ok", "twice", "ok", "twice", "ok"]),
    # Max switches in compression at x = -1.7693 (x^3 - 2x + 2 = 0): k_nl drops from 10.39 to 6.70
    ("Max(x + x**3, 3*x - 2)", [3.0, 5.0, 6.0, 10.0], ["ok", "twice", "twice", "ok"]),
    # f' jumps up by 1 at x = 1, k_nl by 1/2 (3.5 -> 4); k_lin jumps past the gap (3.5 -> 4.5)
    ("x + x**3 + Abs(x - 1)/2 - 1/2", [0.3, 1.0, 1.9, 3.0, 10.0], ["ok"] * 5),
    # k0 = 2/3; k_lin = 1 - e^g/3 < k0 below ln 2; above it 1 + e^g/3 > 5/3 > 1.25 = k_nl(ln 2+), rising
    ("x + Abs(exp(x) - 2)/3 - 1/3", [0.2, 0.5, 2.0, 20.0], ["softened", "ok", "ok", "ok"]),
    # f'' jumps only (f' continuous at 1): k_nl continuous, rising
    ("Piecewise((x + x**3, x < 1), (2 + 4*(x - 1) + 6*(x - 1)**2, True))", [0.3, 2.1, 10.0], ["ok"] * 3),
    # k_nl rises to 2 (tanh written with exp: its float64 k_nl at 1e100 is inf/inf = NaN, mpmath 2);
    # k_lin = 1 + t + t^2 (t = tanh g) exceeds 2 above sigma ~ 1.07: no preimage
    ("2*x - (exp(x) - exp(-x))/(exp(x) + exp(-x)) + log((exp(x) + exp(-x))/2)", [0.3, 1.0, 1.2, 5.0],
     ["ok", "ok", "beyond", "beyond"]),
]


@pytest.mark.parametrize("text, sigmas, kinds", EXAMPLES, ids=[e[0][:40] for e in EXAMPLES])
def test_examples_against_an_independent_route(text, sigmas, kinds):
    law = Law(text)
    res = evaluate(law, np.array(sigmas), errors="flag", estimate_error=True)
    for i, (s, kind) in enumerate(zip(sigmas, kinds)):
        ref = _reference(law, s)
        assert ref[0] == kind, (text, s, ref)            # the hand derivation and the reference agree
        got = _exact_kind(law, s)
        assert got[0] == kind, (text, s, got)
        code = int(res.status[i])
        if kind == "ok":
            assert math.isclose(got[1], ref[1], rel_tol=1e-12), (text, s, got, ref)
            assert code in (OK, LOW_ACCURACY), (text, s, code)
            assert math.isclose(res.feff[i], ref[1], rel_tol=1e-10 if code == OK else 1e-6), (text, s, res.feff[i])
        else:
            assert code in _CODES[kind], (text, s, code, STATUS_MESSAGES[code])


def test_a_jump_is_located_and_bounded_by_its_one_sided_limits():
    law = Law("Piecewise((x + x**2 + x**3, x < 1), (10*x - 7, True))")
    p = knl_profile(law)
    (j,) = p.jumps
    assert j.x == 1.0 and math.isclose(j.k_left, 4.0, rel_tol=1e-15) and math.isclose(j.k_right, 6.0, rel_tol=1e-15)
    assert [pc.rising for pc in p.pieces] == [True, True]     # (10 + f'(-x))/2 on (1, inf): rising again
    with pytest.raises(DomainError, match=r"inside the jump of k_nl = f~' at the kink x = 1 \(from 4 to 6\)"):
        feff_exact(law, "2", 20)
    assert "jump" in FEFF_EXISTS


def test_kinks_are_where_sympy_solves_the_switch():
    """The kink finder (sign scan + bisection) against sympy's solver on the switch functions."""
    cases = {"Max(x + x**3, 3*x - 2)": -X ** 3 + 2 * X - 2, "x + Abs(exp(x) - 2)/3 - 1/3": sp.exp(X) - 2,
             "Min(x + x**3, x + x**2)": X ** 2 - X ** 3}
    for text, u in cases.items():
        want = sorted(abs(complex(r).real) for r in sp.solve(u, X) if sp.im(sp.N(r)) == 0 and sp.N(r) != 0)
        got = [k.x for k in odd_kinks(Law(text))]
        assert len(got) == len(want), (text, got, want)
        with mpmath.workdps(40):
            for g, w in zip(got, want):
                assert abs(g - mpmath.mpf(w)) < 1e-14 * w, (text, g, w)


def test_sixty_digits_past_an_irrational_kink():
    """The exact route past the kink at ln 2, against the closed form worked by hand."""
    law = Law("x + Abs(exp(x) - 2)/3 - 1/3")
    p = feff_exact(law, "0.5", 60)
    with mpmath.workdps(80):   # by hand: k_lin = 1 + e^g/3 = 1 + sinh(x)/3 on the rising piece
        g = mpmath.findroot(lambda t: t + (mpmath.exp(t) - 2) / 3 - mpmath.mpf(1) / 3 - mpmath.mpf("0.5"), 0.7)
        x = mpmath.asinh(mpmath.exp(g))
        F = x + (mpmath.cosh(x) - 2) / 3         # f~(x) = (f(x) - f(-x))/2 for x > ln 2
        assert abs(p.feff - F) < mpmath.mpf(10) ** -58 * F


# ---------------------------------------------------------------------------- the issue's example
_EXAMPLE = "x + Min(exp(x), Piecewise((x, x >= 1), (1, True))) - 1"


def test_the_issue_example_is_refused_for_its_kink_at_zero():
    """Min(exp(x), 1) switches at 0 itself: f'(0+) = 1, f'(0-) = 2, so k0 has no value (the
    library used the mean 1.5, a slope neither side has); refused like a Piecewise slope jump."""
    with pytest.raises(LawError, match=r"f' jumps at x = 0 \(f'\(0\+\) = 1, f'\(0-\) = 2\)"):
        Law(_EXAMPLE)
    for text in ("x + Abs(x)/2", "x + Max(x, 0)/2", "x + Max(x, x**3)"):
        with pytest.raises(LawError, match="f' jumps at x = 0"):
            Law(text)
    for text in ("x*Abs(x) + x", "Min(x + x**3, x + x**2)", "x + Min(x**3, x**5)"):   # slopes agree at 0
        assert Law(text).k0 == 1.0


def test_a_bounded_knl_after_a_jump_is_beyond_not_a_hunt():
    """k_nl = 1 + 3x^2 up to 4 at x = 1, then 4.5 for ever (both sides linear beyond |x| = 1);
    k_lin = 5 for sigma > 2: beyond sup f~' = 4.5 (main: one piece rising to inf, and a bracket hunt)."""
    law = Law("Piecewise((-2 + 4*(x + 1), x < -1), (x + x**3, x < 1), (2 + 5*(x - 1), True))")
    with pytest.raises(DomainError, match=r"beyond the range of k_nl \(sup f~' = 4.5\)"):
        feff_exact(law, "3", 20)
    res = evaluate(law, np.array([1.0, 3.0]), errors="flag")
    assert list(res.status) == [OK, BEYOND_KNL] and math.isclose(res.feff[0], 1.0, rel_tol=1e-13)


# ---------------------------------------------------------------------------- CLI
def _cli(capsys, *args: str):
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("args, needle", [
    ((_EXAMPLE, "--sigma", "3"), "f' jumps at x = 0 (f'(0+) = 1, f'(0-) = 2)"),
    (("Piecewise((x + x**2 + x**3, x < 1), (10*x - 7, True))", "--sigma", "2"), "inside a jump of k_nl"),
    (("Piecewise((x + x**2 + x**3, x < 1), (10*x - 7, True))", "--sigma", "2", "--digits", "20"),
     "inside the jump of k_nl = f~' at the kink x = 1 (from 4 to 6)"),
    (("Min(x + x**3, x + x**2)", "--sigma", "1.9"), "displacement"),   # the float64 message names no count
    (("Min(x + x**3, x + x**2)", "--sigma", "1.9", "--digits", "20"), "at 2 displacements"),
])
def test_cli_refuses_in_one_line(capsys, args, needle):
    code, out, err = _cli(capsys, "feff", *args)
    assert code == 2, err
    assert out == "" and len(err.strip().splitlines()) == 1 and needle in err, err


def test_cli_answers_past_a_kink(capsys):
    code, out, err = _cli(capsys, "feff", "Min(x + x**3, x + x**2)", "--sigma", "2.1", "--json")
    assert code == 0, err
    (row,) = json.loads(out)
    assert math.isclose(row["feff"], _reference(Law("Min(x + x**3, x + x**2)"), 2.1)[1], rel_tol=1e-12)


# ---------------------------------------------------------------------------- properties
_DOMAIN = {NEGATIVE, BEYOND_RANGE}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(kink_laws(), st.lists(st.floats(-2.0, 2.5), min_size=1, max_size=4))
def test_float64_and_exact_agree_on_kink_laws(law, exps):
    """Both answer, or both flag, every point, with the same reason; answered values agree."""
    sig = np.array(sorted({min(10.0 ** e, law.sigma_max * 0.999) for e in exps}))
    res = evaluate(law, sig, errors="flag", estimate_error=True)
    for i, s in enumerate(sig):
        got = _exact_kind(law, float(s))
        code = int(res.status[i])
        where = (law.name, law.params, float(s), got, code, STATUS_MESSAGES[code])
        if got[0] == "ok":
            assert code in (OK, LOW_ACCURACY), where
            if code == OK:
                assert math.isclose(res.feff[i], got[1], rel_tol=1e-10), (*where, res.feff[i])
        elif got[0] == "domain":
            assert code in _DOMAIN, where
        else:
            assert code in _CODES[got[0]], where


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(kink_laws(), st.floats(-1.5, 2.0))
def test_exact_route_agrees_with_the_independent_route_on_kink_laws(law, e):
    s = min(10.0 ** e, law.sigma_max * 0.999)
    ref, got = _reference(law, s), _exact_kind(law, s)
    assert ref[0] == got[0], (law.name, law.params, s, ref, got)
    if ref[0] == "ok":
        assert math.isclose(ref[1], got[1], rel_tol=1e-12), (law.name, s, ref, got)


def test_every_flag_is_an_nsim_error_when_raised():
    law = Law("Piecewise((x + x**2 + x**3, x < 1), (10*x - 7, True))")
    with pytest.raises(NsimError, match="inside a jump"):
        evaluate(law, np.array([2.0]))
