"""Hypothesis strategies over force-extension laws, for property tests here and elsewhere.

>>> from hypothesis import given
>>> from nsim_theory.strategies import laws, stresses
>>> @given(laws(families=["exponential", "wlc"]), st.data())
... def test_mine(law, data):
...     sigma = data.draw(stresses(law))
...     ...

* :func:`laws` draws *NSIM-valid* laws (F_eff exists for every sigma > 0 in range) of
  several parameterised families; every parameter is a keyword that takes a value or
  a strategy, and is validated when the strategy is built.
* :func:`stresses` draws stresses inside a law's range, log-uniformly.
* :func:`invalid_laws` draws :class:`InvalidLaw` cases, each tagged with the error
  type that building it (``stage="construct"``) or evaluating F_eff on it
  (``stage="evaluate"``) must raise.

Parameters are drawn from continuous ranges with every float digit (a fitted value
such as mu = 13.629477828493332), with the round values of the paper and the catalog as
explicit examples that hypothesis tries first and shrinks towards. The symbolic work of a
:class:`~nsim_theory.laws.Law` is shared by its family (parameters stay symbols there), and
laws are cached by family and parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable, Iterable

from hypothesis import strategies as st
from hypothesis.errors import InvalidArgument
from hypothesis.strategies import SearchStrategy

from .errors import DomainError, LawError, NotInvertibleError, NotMonotonicError, NsimError, ParseError
from .laws import Law

__all__ = ["FAMILIES", "laws", "stresses", "invalid_laws", "InvalidLaw", "law_from_family", "buckling_knl_rises",
           "KINK_KINDS", "kink_laws"]

FAMILIES: dict[str, str] = {
    "polynomial": "k0 (x + a2/2 x^2 + a3/3 x^3 + a5/5 x^5), a2 >= 0, a3 > 0, a5 >= 0 (SI Eq. 17)",
    "exponential": "k0 (exp(mu x) - 1) / mu, mu > 0 (the paper's spring)",
    "wlc": "worm-like-chain-like, diverging at x = L: k0 (2L/3) (1/(4 (1 - x/L)^2) - 1/4 + x/L)",
    "powerlaw_buckling": "k0 ((1 + x)^n - 1)/n in tension, k0 x/(1 - x/fb) in compression, "
                         "n > 1, fb >= 2/(n - 1) and, for n < 2 and fb > 3/(2 - n), large enough that k_nl "
                         "keeps rising (see buckling_knl_rises)",
    "piecewise": "exponential (mu) or polynomial (a2, a3) tension branch, cubic or buckling (fb) "
                 "compression branch; with buckling, mu or a2 >= 2/fb (so k_nl rises from k0)",
    "log_stiffening": "k0 (x + x^2 + x^2 log(1 + x)) in tension, k0 x/(1 - x) in compression: S(k) ~ "
                      "k^2/(4 log k) has a slowly varying factor, F_eff/sigma -> 2 slowly",
}

# round values, drawn as explicit examples beside the continuous ranges below
_DEFAULTS: dict[str, list[float]] = {
    "k0": [1.0, 0.5, 2.0, 10.0],
    "a2": [0.0, 0.25, 0.5, 1.0, 2.0],
    "a3": [0.25, 0.5, 1.0, 2.0],
    "a5": [0.0, 0.1, 1.0],
    "mu": [0.5, 1.0, 2.0, 5.0, 20.0, 50.0],
    "L": [0.5, 1.0, 2.0],
    "n": [1.5, 2.0, 2.5, 3.0, 4.0],
    "fb": [1.0, 2.0, 4.0, 8.0],
}
# default continuous range of each parameter: (lo, hi, log-uniform?)
_RANGES: dict[str, tuple[float, float, bool]] = {
    "k0": (0.1, 10.0, True), "a2": (0.0, 2.0, False), "a3": (0.1, 2.0, False), "a5": (0.0, 1.0, False),
    "mu": (0.5, 50.0, True), "L": (0.3, 3.0, True), "n": (1.5, 4.0, False), "fb": (1.0, 8.0, True),
}
# (lower bound, inclusive?, upper bound) of each parameter, for eager validation
_BOUNDS: dict[str, tuple[float, bool, float]] = {
    "k0": (0.0, False, 1e6), "a2": (0.0, True, 1e3), "a3": (0.0, False, 1e3), "a5": (0.0, True, 1e3),
    "mu": (0.0, False, 200.0), "L": (0.0, False, 1e3), "n": (1.0, False, 20.0), "fb": (0.0, False, 1e6),
}


def _param(name: str, value: Any) -> SearchStrategy[float]:
    """A parameter given as None (default set), a number, or a strategy; checked now."""
    lo, inclusive, hi = _BOUNDS[name]
    if value is None:
        return st.one_of(st.sampled_from(_DEFAULTS[name]), _continuous(name))
    if isinstance(value, SearchStrategy):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InvalidArgument(f"{name}={value!r}: pass a number or a hypothesis strategy "
                              f"(e.g. {name}=st.floats({lo if lo else 0.1}, {min(hi, 10)}))")
    ok = (value >= lo if inclusive else value > lo) and value <= hi and math.isfinite(value)
    if not ok:
        rel = ">=" if inclusive else ">"
        raise InvalidArgument(f"{name}={value!r} is out of range: a valid law needs {name} {rel} {lo:g} "
                              f"and {name} <= {hi:g}; pass a value in that range or a strategy")
    return st.just(float(value))


def _continuous(name: str) -> SearchStrategy[float]:
    """Full-precision floats over the parameter's default range (log-uniform for scales)."""
    lo, hi, log = _RANGES[name]
    if not log:
        # no subnormals: a law refuses a number below float64's normal range (nsim_theory.magnitudes)
        return st.floats(lo, hi, allow_nan=False, allow_infinity=False, allow_subnormal=False)
    return st.floats(math.log(lo), math.log(hi)).map(lambda u: min(max(math.exp(u), lo), hi))


_EXPRESSIONS = {
    "polynomial": "k0*(x + a2/2*x**2 + a3/3*x**3 + a5/5*x**5)",
    "exponential": "k0*(exp(mu*x) - 1)/mu",
    "wlc": "k0*(2*L/3)*(1/(4*(1 - x/L)**2) - 1/4 + x/L)",
    "powerlaw_buckling": "Piecewise((k0*((1 + x)**n - 1)/n, x >= 0), (k0*x/(1 - x/fb), True))",
    "log_stiffening": "k0*Piecewise((x + x**2 + x**2*log(1 + x), x >= 0), (x/(1 - x), True))",
}


@lru_cache(maxsize=512)
def law_from_family(family: str, **params: float) -> Law:
    """The law of ``family`` (see :data:`FAMILIES`) with these parameters (cached)."""
    name = f"{family}({_label(params)})"
    if family == "wlc":
        return Law(_EXPRESSIONS[family], domain=(-math.inf, float(params["L"])), name=name, **params)
    if family in _EXPRESSIONS:
        return Law(_EXPRESSIONS[family], name=name, **params)
    if family == "piecewise":
        tension = "(exp(mu*x) - 1)/mu" if "mu" in params else "(x + a2/2*x**2 + a3/3*x**3)"
        compression = "x/(1 - x/fb)" if "fb" in params else "x*(1 + x**2/3)"
        return Law(f"k0*Piecewise(({tension}, x >= 0), ({compression}, True))", name=name, **params)
    raise InvalidArgument(f"unknown family {family!r}; choose from {', '.join(FAMILIES)}")


def _label(params: dict) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in sorted(params.items()))


def laws(*, families: Iterable[str] | None = None, k0: Any = None, a2: Any = None, a3: Any = None,
         a5: Any = None, mu: Any = None, L: Any = None, n: Any = None, fb: Any = None
         ) -> SearchStrategy[Law]:
    """NSIM-valid laws: f' > f'(0) = k0 for every tension and k_nl unbounded, so F_eff exists.

    Parameters (keyword-only; each a number, a strategy, or None: the round values as
    explicit examples, else full-precision floats over a default range)
    ----------
    families
        Names from :data:`FAMILIES` (default all).
    k0
        The unstressed stiffness f'(0) of every family.
    a2, a3, a5
        Polynomial coefficients (family ``polynomial``; a2 and a3 also ``piecewise``).
    mu
        Exponential rate (``exponential``, ``piecewise``).
    L
        Maximum extension of the worm-like chain (``wlc``).
    n, fb
        Tension exponent and compression (buckling) force (``powerlaw_buckling``;
        fb also ``piecewise``). Draws where k_nl of ``powerlaw_buckling`` would not rise
        everywhere are rejected (:func:`buckling_knl_rises`: fb < 2/(n - 1) dips below k0
        first; n near 1 with a large fb falls again); two such fixed values raise InvalidArgument at once.
    """
    names = list(FAMILIES) if families is None else list(families)
    if isinstance(families, str):
        raise InvalidArgument(f"families={families!r}: pass a list of names, e.g. families=[{families!r}]")
    unknown = [f for f in names if f not in FAMILIES]
    if unknown or not names:
        raise InvalidArgument(f"families={names!r}: unknown {unknown!r}; choose one or more of "
                              f"{', '.join(FAMILIES)}" if unknown else "families must not be empty")
    ps = {k: _param(k, v) for k, v in dict(k0=k0, a2=a2, a3=a3, a5=a5, mu=mu, L=L, n=n, fb=fb).items()}
    if ("powerlaw_buckling" in names and isinstance(n, (int, float)) and isinstance(fb, (int, float))
            and not buckling_knl_rises(n, fb)):
        raise InvalidArgument(f"n={n!r}, fb={fb!r}: k_nl of powerlaw_buckling does not rise everywhere there "
                              f"(fb must be >= 2/(n - 1) = {2 / (n - 1):.6g}, and not so large that k_nl falls "
                              "again); pass values that strategies.buckling_knl_rises accepts")

    def family(name: str) -> SearchStrategy[Law]:
        if name == "polynomial":
            keys = ("k0", "a2", "a3", "a5")
        elif name == "exponential":
            keys = ("k0", "mu")
        elif name == "wlc":
            keys = ("k0", "L")
        elif name == "powerlaw_buckling":
            keys = ("k0", "n", "fb")
        elif name == "log_stiffening":
            keys = ("k0",)
        else:
            return _piecewise(ps)
        strat = st.fixed_dictionaries({k: ps[k] for k in keys})
        if name == "powerlaw_buckling":
            strat = strat.filter(lambda d: buckling_knl_rises(d["n"], d["fb"]))
        return strat.map(lambda d, _n=name: law_from_family(_n, **d))

    return st.one_of([family(f) for f in names])


def buckling_knl_rises(n: float, fb: float) -> bool:
    """Whether k_nl of ``powerlaw_buckling`` rises on all of x > 0, so F_eff exists at every stress.

    2 f~''(x)/k0 = (n - 1)(1 + x)^(n-2) - 2 fb^2/(fb + x)^3 >= 0 for every x > 0, i.e.
    h(x) = (n - 1)(1 + x)^(n-2)(fb + x)^3 >= 2 fb^2. At x = 0 that is fb >= 2/(n - 1) (k_nl rises
    from k0); h decreases first only where (n - 2) fb + 3 < 0, down to its one minimum at
    x* = ((2 - n) fb - 3)/(n + 1) (n = 1.1, fb = 100: k_nl falls from x = 6.3 to 177 and F_eff does
    not exist for sigma above about 0.3).
    """
    if not (n > 1 and fb > 0) or fb < 2 / (n - 1):
        return False
    if (n - 2) * fb + 3 >= 0:
        return True
    x = ((2 - n) * fb - 3) / (n + 1)
    return (n - 1) * (1 + x) ** (n - 2) * (fb + x) ** 3 >= 2 * fb * fb


def _piecewise(ps: dict) -> SearchStrategy[Law]:
    tension = st.one_of(st.fixed_dictionaries({"mu": ps["mu"]}),
                        st.fixed_dictionaries({"a2": ps["a2"], "a3": ps["a3"]}))
    compression = st.one_of(st.just({}), st.fixed_dictionaries({"fb": ps["fb"]}))
    # {} is a cubic compression branch x + x^3/3 (a linear one trips Law's validation:
    # lambdified mpmath f' returns an int there)
    # buckling softens k_nl near 0 unless the tension branch curves up at least as fast:
    # f~''(0+) = k0 (f_+''(0) - 2/fb) / 2 >= 0, i.e. mu (or a2) >= 2/fb
    def rises(t) -> bool:
        return "fb" not in t[2] or t[1].get("mu", t[1].get("a2", 0.0)) >= 2 / t[2]["fb"]
    return st.tuples(ps["k0"], tension, compression).filter(rises).map(
        lambda t: law_from_family("piecewise", k0=t[0], **t[1], **t[2]))


def stresses(law: Law, *, min_value: float = 1e-12, max_value: float = 1e8,
             allow_zero: bool = False) -> SearchStrategy[float]:
    """Stresses in [min_value, max_value] and below sup f, drawn log-uniformly."""
    for name, v in (("min_value", min_value), ("max_value", max_value)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v > 0 and math.isfinite(v)):
            raise InvalidArgument(f"{name}={v!r}: pass a positive finite stress (use allow_zero=True "
                                  "to include sigma = 0)")
    top = min(max_value, law.sigma_max * (1 - 1e-9))
    if not min_value < top:
        raise InvalidArgument(f"min_value={min_value!r} must be below max_value={max_value!r} and below "
                              f"sup f = {law.sigma_max:g} of {law.name}")
    lo, hi = math.log10(min_value), math.log10(top)
    s = st.floats(lo, hi, allow_nan=False).map(lambda e: min(10.0 ** e, top))
    return st.one_of(st.just(0.0), s) if allow_zero else s


@dataclass(frozen=True)
class InvalidLaw:
    """A law that must fail, and how: ``make()`` (stage "construct") or
    ``evaluate(make(), sigma)`` (stage "evaluate") raises ``error``."""

    description: str
    make: Callable[[], Law]
    error: type[NsimError]
    stage: str = "construct"
    sigma: float = 1.0

    def __repr__(self) -> str:
        return f"InvalidLaw({self.description!r}, raises {self.error.__name__} at {self.stage})"


def invalid_laws() -> SearchStrategy[InvalidLaw]:
    """Invalid laws of every kind, each tagged with the error it must raise."""
    small = st.sampled_from([0.5, 1.0, 2.0])
    cases = [
        small.map(lambda c: InvalidLaw(f"f(0) = {c} != 0", lambda: Law(f"x + x**3 + {c}"), LawError)),
        small.map(lambda c: InvalidLaw(f"f'(0) = -{c} <= 0", lambda: Law(f"-{c}*x + x**3"), LawError)),
        small.map(lambda c: InvalidLaw(f"slope jumps at 0 (1 vs {c + 1})",
                                       lambda: Law(f"Piecewise((x + x**3, x >= 0), ({c + 1}*x, True))"),
                                       LawError)),
        small.map(lambda c: InvalidLaw(f"decreasing in tension beyond x = {(1 / (3 * c)) ** .5:.3g}",
                                       lambda: Law(f"x - {c}*x**3"), NotMonotonicError)),
        st.sampled_from(["x +* 2", "__import__('os').system('true')", "x.__class__", "lambda: 1", ""]).map(
            lambda s: InvalidLaw(f"unparsable {s!r}", lambda: Law(s), ParseError)),
        small.map(lambda c: InvalidLaw(f"parameter without a value (mu, c={c})",
                                       lambda: Law(f"exp(mu*x) - {c}*x + {c}*x - 1"), LawError)),
        small.map(lambda c: InvalidLaw(f"odd part linear: x + {c} x^2",
                                       lambda: Law(f"x + {c}*x**2"), NotInvertibleError, "evaluate")),
        small.map(lambda c: InvalidLaw(f"linear spring k = {c}", lambda: Law(f"{c}*x"),
                                       NotInvertibleError, "evaluate")),
        small.map(lambda c: InvalidLaw(f"softens in tension (a2 = -{c}): k_lin < k0 at small stress",
                                       lambda: Law(f"x - {c}/2*x**2 + {c * c}/3*x**3"), DomainError,
                                       "evaluate", 1e-3)),
        small.map(lambda c: InvalidLaw(f"stress {2 + c} beyond sup f = 4/3 of x + x^3/3 on (-1, 1)",
                                       lambda: Law("x + x**3/3", domain=(-1, 1)), DomainError,
                                       "evaluate", 2 + c)),
        small.map(lambda c: InvalidLaw(f"negative stress -{c}", lambda: Law("exponential"),
                                       DomainError, "evaluate", -c)),
    ]
    return st.one_of(cases)


# ---------------------------------------------------------------------------- kink laws
KINK_KINDS: dict[str, str] = {
    "minmax": "Min or Max of two smooth laws with the same k0 (a polynomial, an exponential): they touch at 0 "
              "(no kink there) and cross away from it, where f' jumps",
    "piecewise_d2": "Piecewise switching at x0 != 0 (either side) to a quadratic continuing f and f': f'' jumps",
    "piecewise_d1": "Piecewise switching at x0 != 0 (either side) to a quadratic continuing f only: f' jumps",
    "abs": "a smooth law plus w (|x - c| - |c|), 0 < w < k0, c != 0: f' jumps by 2 w at c",
}


_SMOOTH = {"polynomial": "k0*(x + {p}2/2*x**2 + {p}3/3*x**3)", "exponential": "k0*(exp({p}mu*x) - 1)/{p}mu"}


def kink_laws(*, kinds: Iterable[str] | None = None) -> SearchStrategy[Law]:
    """Laws with kinks away from 0 (see :data:`KINK_KINDS`), where k_nl = f~' jumps.

    Every draw is a valid law (f(0) = 0, f' continuous at 0 and positive in tension); F_eff
    exists at some stresses, not at others (k_lin inside a jump of k_nl, or reached twice):
    for testing that every route answers, or flags, the same points. The kink position and
    the jumps are parameters (a few shapes, so the symbolic work is shared; values exact as
    typed, so f is continuous at its kink exactly).
    """
    names = list(KINK_KINDS) if kinds is None else list(kinds)
    if isinstance(kinds, str):
        raise InvalidArgument(f"kinds={kinds!r}: pass a list of names, e.g. kinds=[{kinds!r}]")
    unknown = [k for k in names if k not in KINK_KINDS]
    if unknown or not names:
        raise InvalidArgument(f"kinds={names!r}: choose one or more of {', '.join(KINK_KINDS)}")
    q = lambda lo, hi: st.floats(lo, hi, allow_nan=False).map(lambda v: round(v, 6))  # noqa: E731
    k0s = st.sampled_from([1.0, 2.0, 0.5])

    def smooth(prefix: str):
        """(expression, parameters) of a smooth law with k0: a polynomial or an exponential."""
        return st.one_of(
            st.tuples(q(0, 2), q(0.1, 2)).map(lambda t: (_SMOOTH["polynomial"].format(p=prefix),
                                                          {prefix + "2": t[0], prefix + "3": t[1]})),
            q(0.5, 5).map(lambda v: (_SMOOTH["exponential"].format(p=prefix), {prefix + "mu": v})))

    def minmax(t) -> Law:
        op, k0, (ga, pa), (gb, pb) = t
        return Law(f"{op}({ga}, {gb})", k0=k0, **pa, **pb)

    def piecewise(t, jump_slope: bool) -> Law:
        k0, (g, pg), x0, s2, J = t
        gx0 = g.replace("x", "x0").replace("ex0p", "exp")
        slope = "k0*(1 + a2*x0 + a3*x0**2)" if "a2" in pg else "k0*exp(amu*x0)"
        s1 = f"J*{slope}" if jump_slope else slope
        sign = "+" if x0 > 0 else "-"
        cont = f"{gx0} + {s1}*(x - x0) {sign} s2*(x - x0)**2"
        text = (f"Piecewise(({g}, x < x0), ({cont}, True))" if x0 > 0
                else f"Piecewise(({cont}, x < x0), ({g}, True))")
        return Law(text, k0=k0, x0=x0, s2=s2, **pg, **({"J": J} if jump_slope else {}))

    def with_abs(t) -> Law:
        k0, (g, pg), c, w = t
        return Law(f"{g} + w*k0*(Abs(x - c) - Abs(c))", k0=k0, c=c, w=w, **pg)

    x0s = st.one_of(q(0.2, 3), q(-3, -0.2))
    cases = {
        "minmax": st.tuples(st.sampled_from(["Min", "Max"]), k0s, smooth("a"), smooth("b")).filter(
            lambda t: t[2][1].get("a2", -1) != t[3][1].get("b2", -1)
            and t[2][1].get("amu", -1) != t[3][1].get("bmu", -1)).map(minmax),
        "piecewise_d2": st.tuples(k0s, smooth("a"), x0s, q(0, 3), st.just(1.0)).map(lambda t: piecewise(t, False)),
        "piecewise_d1": st.tuples(k0s, smooth("a"), x0s, q(0, 3), q(0.3, 3).filter(lambda v: abs(v - 1) > 0.05)).map(
            lambda t: piecewise(t, True)),
        "abs": st.tuples(k0s, smooth("a"), x0s, q(0.05, 0.95)).map(with_abs),
    }
    return st.one_of([cases[k] for k in names])
