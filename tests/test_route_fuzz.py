"""Fuzz that compares: drawn laws that evaluate, the float64 route against the exact route point by
point, and both against an existence check of their own.

Each law is ``x + c1*g1(x) + ...``: one stiffening odd term (so most draws have an F_eff) and up
to two others, smooth, kinked (``x*Abs(x)``, ``Heaviside``, ``Max``), with poles (``tan``,
``atanh``), bounded (``x**3/(1 + x**2)``) or softening (``-x**3/3``). Every term comes with its
value and derivative written by hand in mpmath, so the check below shares nothing with the law's
parsing, compilation, series or k_nl profile:

* gamma solves f(gamma) = sigma and k_lin = f'(gamma), by bisection at 40 digits;
* the roots of k_nl(x) = (f'(x) + f'(-x))/2 = k_lin are counted on a grid over the odd domain (to
  1e8 where it has no end): 500 log-spaced points, both sides of each kink, and each local
  extremum of k_nl - k_lin on the grid refined (a pair of roots between two points); each sign
  change is bisected and called a crossing (k_nl continuous there) or a jump;
* one crossing and no jump: F_eff exists, is (f(x) - f(-x))/2 at the root, and both routes must
  give it; several crossings: it is not unique; a jump alone: k_lin lies in it; nothing, with
  k_nl below k_lin everywhere: k_nl never reaches it. A root closer to a pole than 40 digits
  resolve is left unjudged.

The test counts the examples where float64 and exact both answered at some stress and asserts
they are at least half (the counts are printed under ``-s``).
"""

from __future__ import annotations

import math

import mpmath
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nsim_theory.errors import NsimError
from nsim_theory.exact import feff_exact
from nsim_theory.laws import Law
from nsim_theory.numeric import BEYOND_KNL, IN_JUMP, LOW_ACCURACY, NOT_INVERTIBLE, OK, SOFTENED, evaluate
from nsim_theory.strategies import stresses

_ONE = mpmath.mpf(1)


def _heaviside(x):
    return _ONE if x > 0 else mpmath.mpf(0)


#: text, value, derivative and the end of its domain (x < end, and x > -end), per term
_ODD = {
    "x**3": (lambda x: x ** 3, lambda x: 3 * x ** 2, math.inf),
    "x**5": (lambda x: x ** 5, lambda x: 5 * x ** 4, math.inf),
    "(sinh(x) - x)": (lambda x: mpmath.sinh(x) - x, lambda x: mpmath.cosh(x) - 1, math.inf),
    "x*Abs(x)": (lambda x: x * abs(x), lambda x: 2 * abs(x), math.inf),
    "(tan(x) - x)": (lambda x: mpmath.tan(x) - x, lambda x: mpmath.tan(x) ** 2, "pi/2"),
    "x*(exp(x**2) - 1)": (lambda x: x * (mpmath.exp(x * x) - 1),
                          lambda x: mpmath.exp(x * x) * (1 + 2 * x * x) - 1, math.inf),
    "(atanh(x) - x)": (lambda x: mpmath.atanh(x) - x, lambda x: x * x / (1 - x * x), 1.0),
    "x**3/(1 + x**2)": (lambda x: x ** 3 / (1 + x * x), lambda x: x * x * (3 + x * x) / (1 + x * x) ** 2, math.inf),
}
_OTHER = {
    "x**2": (lambda x: x * x, lambda x: 2 * x, math.inf),
    "x**3": _ODD["x**3"],
    "(exp(x) - 1 - x)": (lambda x: mpmath.exp(x) - 1 - x, lambda x: mpmath.exp(x) - 1, math.inf),
    "Heaviside(x)*x**2": (lambda x: _heaviside(x) * x * x, lambda x: 2 * x * _heaviside(x), math.inf),
    "(cosh(x) - 1)": (lambda x: mpmath.cosh(x) - 1, mpmath.sinh, math.inf),
    "Abs(x)**3": (lambda x: abs(x) ** 3, lambda x: 3 * x * abs(x), math.inf),
    "Piecewise(((x - 1)**3, x >= 1), (0, True))": (lambda x: (x - 1) ** 3 if x >= 1 else 0 * x,
                                                   lambda x: 3 * (x - 1) ** 2 if x >= 1 else 0 * x, math.inf),
    "Max(x - 1, 0)": (lambda x: max(x - 1, 0 * x), lambda x: _ONE if x > 1 else 0 * x, math.inf),   # f' jumps at 1
}
#: where a term's f' is not smooth for x > 0: the grid holds points on either side
_KINKS = (1,)
_PHI = (mpmath.sqrt(5) - 1) / 2
_ODD_COEFFICIENTS = ["1", "1/3", "2", "1/10", "5"]
_OTHER_COEFFICIENTS = ["1", "1/2", "-1/3", "1/5", "3"]


@st.composite
def _drawn_laws(draw):
    """``(text, f, f', end of the domain)`` of a law x + c1*g1 + ... as typed and as written out."""
    terms = [(draw(st.sampled_from(_ODD_COEFFICIENTS)), draw(st.sampled_from(sorted(_ODD))), _ODD)]
    for name in draw(st.lists(st.sampled_from(sorted(_OTHER)), max_size=2, unique=True)):
        terms.append((draw(st.sampled_from(_OTHER_COEFFICIENTS)), name, _OTHER))
    text = "x + " + " + ".join(f"({c})*{name}" for c, name, _ in terms)
    # each coefficient as (numerator, denominator): divided at the precision of the call
    parts = [(tuple(int(v) for v in (c + "/1").split("/")[:2]), table[name]) for c, name, table in terms]
    ends = [table[name][2] for _, name, table in terms]

    def end():
        """The end of f's domain at the working precision."""
        return min((mpmath.pi / 2 if e == "pi/2" else mpmath.mpf(e)) for e in ends)

    def f(x):
        return x + mpmath.fsum(mpmath.mpf(p) / q * g(x) for (p, q), (g, _, _) in parts)

    def df(x):
        return 1 + mpmath.fsum(mpmath.mpf(p) / q * d(x) for (p, q), (_, d, _) in parts)
    return text, f, df, end


def _bisect(g, lo, hi, steps: int = 200):
    """Shrink [lo, hi] around a sign change of g (g(lo) < 0 < g(hi), or the other way)."""
    neg = g(lo) < 0
    for _ in range(steps):
        mid = (lo + hi) / 2
        if (g(mid) < 0) == neg:
            lo = mid
        else:
            hi = mid
    return lo, hi


def _extremum(g, a, b, sign: int):
    """Where g is largest (``sign=+1``) or smallest (-1) on [a, b]: golden-section search."""
    for _ in range(130):
        c, d = b - _PHI * (b - a), a + _PHI * (b - a)
        if sign * g(c) > sign * g(d):
            b = d
        else:
            a = c
    return (a + b) / 2


def _independent(f, df, end, sigma: float) -> dict:
    """The chain at ``sigma`` from the hand-written f and f': k_lin, and the crossings and jumps
    of k_nl = k_lin on a grid over the odd domain (with F_eff where there is one crossing).
    ``unresolved``: a root lies closer to a pole than 1e-30 (atanh at sigma = 100: 1e-87)."""
    sigma = mpmath.mpf(repr(sigma))
    pole = end()
    top = pole * (1 - mpmath.mpf(10) ** -30) if mpmath.isfinite(pole) else mpmath.mpf(10) ** 8
    hi = top
    while not mpmath.isfinite(pole) and f(hi) < sigma:
        hi *= 4
    out = {"unresolved": f(hi) < sigma, "softened": False, "crossings": [], "jumps": 0}
    if out["unresolved"]:
        return out
    lo, hi = _bisect(lambda x: f(x) - sigma, mpmath.mpf(0), hi)
    k_lin = out["k_lin"] = df((lo + hi) / 2)
    out["softened"] = k_lin <= 1 + mpmath.mpf(10) ** -30
    if out["softened"]:
        return out
    g = lambda x: (df(x) + df(-x)) / 2 - k_lin  # noqa: E731
    xs = [mpmath.mpf(10) ** e for e in np.linspace(-10, float(mpmath.log10(top)), 500)]
    xs += [k + d * mpmath.mpf(10) ** -25 for k in _KINKS for d in (-1, 1) if k < top]
    xs.sort()
    values = [g(x) for x in xs]
    # a pair of crossings between two grid points has an extremum of g between them: each local
    # extremum on the grid, refined, joins the grid
    extra = [_extremum(g, xs[i - 1], xs[i + 1], +1 if values[i] > values[i - 1] else -1)
             for i in range(1, len(xs) - 1) if (values[i] - values[i - 1]) * (values[i + 1] - values[i]) < 0]
    if extra:
        xs = sorted(xs + extra)
        values = [g(x) for x in xs]
    out["unresolved"] = mpmath.isfinite(pole) and values[-1] < 0    # the crossing may lie beyond the grid
    for a, b, ga, gb in zip(xs, xs[1:], values, values[1:]):
        if (ga < 0) != (gb < 0):
            # across a jump |g| at the ends of the bracket stays the jump's size as it shrinks; at a
            # crossing it falls with the bracket (to the rounding of g, which near a pole is large)
            a, b = _bisect(g, a, b, 40)
            wide = abs(g(a)) + abs(g(b))
            a, b = _bisect(g, a, b, 160)
            if abs(g(a)) + abs(g(b)) < 1e-2 * wide:
                out["crossings"].append((a + b) / 2)
            else:
                out["jumps"] += 1
    out["beyond"] = not out["crossings"] and not out["jumps"] and max(values) < 0
    if len(out["crossings"]) == 1 and not out["jumps"]:
        x = out["crossings"][0]
        out["feff"] = (f(x) - f(-x)) / 2
    return out


def test_drawn_laws_compare_the_float64_route_with_the_exact_route_and_an_existence_check():
    seen = {"examples": 0, "compared": 0, "points": 0, "existence": 0}

    @settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)
    @given(_drawn_laws(), st.data())
    def one(drawn, data):
        text, f, df, end = drawn
        seen["examples"] += 1
        try:
            law = Law(text)
        except NsimError:
            return
        sigmas = np.array(sorted(data.draw(st.lists(stresses(law, min_value=1e-6, max_value=1e3),
                                                    min_size=3, max_size=3))))
        res = evaluate(law, sigmas, errors="flag", estimate_error=True)
        compared = 0
        with mpmath.workdps(40):
            for i, s in enumerate(sigmas):
                status = int(res.status[i])
                truth = _independent(f, df, end, float(s))
                if truth["unresolved"]:
                    pass
                elif truth["softened"]:
                    assert status == SOFTENED, (text, s, status)
                elif len(truth["crossings"]) == 1 and not truth["jumps"]:
                    assert status in (OK, LOW_ACCURACY), (text, s, status, truth)
                    rel = 1e-9 if status == OK else max(1e-9, 4 * float(res.error_estimate[i]))
                    assert float(truth["feff"]) == pytest.approx(res.feff[i], rel=rel), (text, s)
                elif len(truth["crossings"]) >= 2:
                    assert status == NOT_INVERTIBLE, (text, s, status, truth)
                elif not truth["crossings"] and truth["jumps"] == 1:
                    assert status == IN_JUMP, (text, s, status, truth)
                elif truth.get("beyond"):
                    assert status == BEYOND_KNL, (text, s, status, truth)
                seen["existence"] += not truth["unresolved"]
                if status != OK:
                    continue
                point = feff_exact(law, repr(float(s)), 16)       # the float64 answer must have an exact one
                assert float(point.feff) == pytest.approx(res.feff[i], rel=1e-9), (text, s)
                compared += 1
        seen["points"] += compared
        seen["compared"] += compared > 0

    one()
    print(f"\n{seen['compared']} of {seen['examples']} examples compared the routes ({seen['points']} points)")
    assert seen["examples"] >= 20 and seen["compared"] >= 0.5 * seen["examples"], seen
