"""The one type for a force-extension law f(x): x is the extension, f the tension.

A :class:`Law` is built once from a sympy expression (or a string, or a catalog name)
and serves all three sides of the library: the symbolic side (``law.f``, ``law.odd``,
derivatives, energy), the exact side (``law.mp``: mpmath callables) and the fast side
(``law.np``: vectorised numpy callables).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from types import SimpleNamespace
from typing import Callable

import mpmath
import numpy as np
import sympy as sp

from .catalog import CATALOG, polynomial_expression
from .errors import LawError, NotMonotonicError, ParseError
from .parsing import X, parse_law_expression

__all__ = ["Law", "X", "as_law"]

_T = sp.Symbol("t", real=True)
_CALLABLES = ("f", "df", "d2f", "odd", "dodd", "d2odd", "energy")


def _exact(value: float | int | str | sp.Expr) -> sp.Expr:
    """A parameter value as an exact sympy number (0.1 means 1/10, as typed)."""
    if isinstance(value, sp.Basic):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise LawError(f"parameter values must be numbers, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise LawError(f"parameter values must be finite, got {value!r}")
    return sp.Rational(str(value)) if not isinstance(value, int) else sp.Integer(value)


@dataclass(frozen=True)
class ValidationReport:
    """How a law was checked on construction."""

    monotonic: str          # "symbolic" (proved by sympy) or "numeric" (checked on a grid)
    grid_points: int        # points of the numeric check (0 when proved symbolically)
    compression_monotonic: bool = True   # f increasing for x < 0 too
    compression_note: str = ""           # where it is not, when it is not

    @property
    def stable(self) -> bool:
        """f' > 0 on the whole domain: required of a spring in a network."""
        return self.compression_monotonic


class Law:
    """A force-extension law f(x), validated on construction.

    Parameters
    ----------
    expr
        A sympy expression in ``x`` (use :data:`X`), a string such as
        ``"exp(mu*x) - 1"``, or a catalog name (``"exponential"``, ``"wlc"``, ...).
    domain
        Open interval of extensions where f is defined, ``(lo, hi)`` with ``lo < 0 < hi``;
        the catalog sets it (the worm-like chain lives on x < 1), default the real line.
    name
        A label for tables and plots.
    **params
        Values of the expression's parameters; catalog defaults fill the rest.

    Raises
    ------
    ParseError, LawError, NotMonotonicError
        If the expression is malformed, a parameter is missing, f(0) != 0,
        f'(0) <= 0, f' jumps at 0, or f is not increasing in tension (x > 0).
        A law that decreases somewhere in compression is accepted, since the 1D NSIM
        chain needs f^-1 only for x >= 0, but ``law.validation.stable`` is False and
        the lattice refuses it.
    """

    def __init__(self, expr: str | sp.Expr, *, domain: tuple[float, float] | None = None,
                 name: str | None = None, **params: float) -> None:
        entry = CATALOG.get(expr) if isinstance(expr, str) else None
        if entry is not None:
            values = {**entry.defaults, **params}
            text = polynomial_expression(values) if entry.name == "polynomial" else entry.expression
            symbolic = parse_law_expression(text)
            domain = entry.domain if domain is None else domain
            name = entry.name if name is None else name
            params = values
        elif isinstance(expr, str):
            symbolic = parse_law_expression(expr)
        elif isinstance(expr, sp.Expr):
            symbolic = expr.subs({s: X for s in expr.free_symbols if s.name == "x" and s != X})
        else:
            raise ParseError(f"a law is a string or a sympy expression, got {type(expr).__name__}")

        free = {s.name: s for s in symbolic.free_symbols if s != X}
        missing = sorted(set(free) - set(params))
        if missing:
            raise LawError(f"parameter(s) {', '.join(missing)} of f(x) = {symbolic} have no value; "
                           f"pass them as keywords, e.g. {missing[0]}=1.0")
        extra = sorted(set(params) - set(free))
        if extra:
            raise LawError(f"parameter(s) {', '.join(extra)} do not appear in f(x) = {symbolic}")
        self.symbolic: sp.Expr = symbolic
        self.params: dict[str, float] = {k: float(v) for k, v in params.items()}
        self.f: sp.Expr = symbolic.subs({free[k]: _exact(v) for k, v in params.items()})
        lo, hi = (-math.inf, math.inf) if domain is None else (float(domain[0]), float(domain[1]))
        if not lo < 0 < hi:
            raise LawError(f"the domain must contain x = 0 in its interior, got ({lo}, {hi})")
        self.domain: tuple[float, float] = (lo, hi)
        self.name: str = name if name is not None else str(symbolic)
        self.validation: ValidationReport = self._validate()

    # ----------------------------------------------------------------- symbolic side
    @cached_property
    def df(self) -> sp.Expr:
        """f'(x): the linear stiffness of the prestrained two-spring model (SI Eq. 6)."""
        return sp.diff(self.f, X)

    @cached_property
    def d2f(self) -> sp.Expr:
        return sp.diff(self.df, X)

    @cached_property
    def odd(self) -> sp.Expr:
        """The odd part f~(x) = (f(x) - f(-x))/2: the reference probe curve F_ref (SI Eq. 5)."""
        return (self.f - self.f.subs(X, -X)) / 2

    @cached_property
    def dodd(self) -> sp.Expr:
        """f~'(x) = k_nl(x), the nonlinear differential stiffness (SI Eq. 7)."""
        return sp.diff(self.odd, X)

    @cached_property
    def d2odd(self) -> sp.Expr:
        return sp.diff(self.dodd, X)

    @cached_property
    def energy(self) -> sp.Expr:
        """The spring energy E(x) = integral of f from 0 to x, real on each side of 0.

        Integrated piece by piece; a ``log(a)`` whose argument is negative on a side is
        rewritten ``log(-a)`` (the constant i*pi cancels in E(x) - E(0)), so the numpy
        callable stays real where sympy's antiderivative would not.
        """
        sides = {}
        for side in (+1, -1):
            probe = sp.Rational(side, 10**12)
            anti = sp.integrate(self.branch(side), X)
            anti = anti.replace(lambda e: isinstance(e, sp.log) and bool(e.args[0].subs(X, probe) < 0),
                                lambda e: sp.log(-e.args[0]))
            sides[side] = sp.simplify(anti - sp.limit(anti, X, 0, "+" if side > 0 else "-"))
        if sp.simplify(sides[1] - sides[-1]) == 0:
            return sides[1]
        return sp.Piecewise((sides[1], X >= 0), (sides[-1], True))

    def branch(self, side: int = +1) -> sp.Expr:
        """The expression of f valid just right (``side=+1``) or left (``-1``) of x = 0.

        For a Piecewise law this picks the piece whose condition holds at x = ±1e-12;
        for any other law it is ``f`` itself.
        """
        if not self.f.has(sp.Piecewise):
            return self.f
        probe = sp.Rational(side, 10**12)
        f = sp.piecewise_fold(self.f)
        if not isinstance(f, sp.Piecewise):
            return f
        for piece, cond in f.args:
            if bool(cond.subs(X, probe)):
                return piece
        raise LawError(f"no piece of {self.f} is defined at x = {float(probe):g}")

    @property
    def k0(self) -> float:
        """Linear stiffness of the unstressed spring, f'(0)."""
        return float(self._k0)

    @cached_property
    def _k0(self) -> sp.Expr:
        return sp.diff(self.branch(+1), X).subs(X, 0)

    @property
    def odd_domain(self) -> tuple[float, float]:
        """Where f~ is defined: the largest interval symmetric about 0 inside the domain."""
        m = min(-self.domain[0], self.domain[1])
        return (-m, m)

    @cached_property
    def sigma_max(self) -> float:
        """Supremum of the tension f on the domain (the largest stress NSIM can see)."""
        value = sp.limit(self.branch(+1), X, sp.oo if math.isinf(self.domain[1]) else self.domain[1], "-")
        return float(value) if value.is_finite else math.inf

    # ----------------------------------------------------------------- callables
    @cached_property
    def np(self) -> SimpleNamespace:
        """Vectorised numpy callables ``f, df, d2f, odd, dodd, d2odd, energy`` of x."""
        return SimpleNamespace(**{k: self._lambdify(k, "numpy") for k in _CALLABLES})

    @cached_property
    def mp(self) -> SimpleNamespace:
        """mpmath callables (precision set by ``mpmath.mp``) ``f, df, d2f, odd, dodd, d2odd, energy``."""
        return SimpleNamespace(**{k: self._lambdify(k, "mpmath") for k in _CALLABLES})

    def _lambdify(self, which: str, module: str) -> Callable:
        expr = getattr(self, which)
        fn = sp.lambdify(X, expr, modules=module)
        if module == "numpy" and not expr.has(X):
            const = fn(0.0)
            return lambda x, _c=const: np.full(np.shape(x), _c, dtype=float)
        fn.__doc__ = f"{which}(x) = {expr}"
        return fn

    # ----------------------------------------------------------------- validation
    def _validate(self) -> ValidationReport:
        for side in (+1, -1):
            piece = self.branch(side)
            f0 = sp.simplify(piece.subs(X, 0))
            if f0 != 0:
                raise LawError(f"f(0) = {f0} for f(x) = {self.f}: a force-extension law has f(0) = 0 "
                               "(subtract the constant)")
        slopes = [sp.simplify(sp.diff(self.branch(s), X).subs(X, 0)) for s in (+1, -1)]
        if not all(s.is_real and s.is_finite for s in slopes) or not slopes[0] > 0:
            raise LawError(f"f'(0) = {slopes[0]} for f(x) = {self.f}: the unstressed stiffness must be "
                           "positive and finite")
        if sp.simplify(slopes[0] - slopes[1]) != 0:
            raise LawError(f"f' jumps at x = 0 (f'(0+) = {slopes[0]}, f'(0-) = {slopes[1]}): "
                           "k_lin and k_nl would start from different k0")
        try:
            proved = bool(sp.simplify(self.df).is_positive)
        except Exception:  # sympy's assumption system can fail on Piecewise
            proved = False
        if proved and all(map(math.isinf, self.domain)):
            return ValidationReport("symbolic", 0)
        grid = self._check_grid()
        compression_note = ""
        with mpmath.workdps(30):
            df = self.mp.df
            for x in grid:
                try:
                    value = df(mpmath.mpf(x))
                except (ZeroDivisionError, ValueError, OverflowError) as exc:
                    raise LawError(f"f'({x:.6g}) cannot be evaluated for f(x) = {self.f} ({exc}); "
                                   "restrict the law with domain=(lo, hi)") from None
                if isinstance(value, (int, float)):  # a constant piece lambdifies to a Python number
                    value = mpmath.mpf(value)
                if not isinstance(value, mpmath.mpf) or not mpmath.isfinite(value):
                    raise LawError(f"f'({x:.6g}) = {value} is not a finite real number for f(x) = {self.f}; "
                                   "restrict the law with domain=(lo, hi)")
                if value <= 0 and x > 0:
                    raise NotMonotonicError(
                        f"f(x) = {self.f} is not increasing in tension: f'({x:.6g}) = "
                        f"{mpmath.nstr(value, 6)} <= 0, so f^-1 (stress -> strain) does not exist")
                if value <= 0 and not compression_note:
                    compression_note = (f"f'({x:.6g}) = {mpmath.nstr(value, 6)} <= 0: f decreases in "
                                        "compression (allowed in 1D NSIM, refused as a network spring)")
        return ValidationReport("numeric", len(grid), not compression_note, compression_note)

    def _check_grid(self) -> np.ndarray:
        """Points where monotonicity is checked: dense near 0, logarithmic out to the edges."""
        lo, hi = self.domain
        mags = np.logspace(-6, 3, 400)
        right = mags[mags < hi] if math.isfinite(hi) else mags
        left = -mags[mags < -lo] if math.isfinite(lo) else -mags
        edges = []
        for end, sgn in ((hi, 1), (lo, -1)):
            if math.isfinite(end):
                edges.append(end - sgn * np.logspace(-1, -9, 60) * abs(end))
        grid = np.unique(np.concatenate([left, right, *edges]))
        return grid[np.argsort(np.abs(grid), kind="stable")]  # report the failure nearest 0

    # ----------------------------------------------------------------- dunder
    def with_params(self, **params: float) -> "Law":
        """A copy with some parameter values changed."""
        return Law(self.symbolic, domain=self.domain, name=self.name, **{**self.params, **params})

    def _key(self) -> tuple:
        return (sp.srepr(self.f), self.domain)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Law) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        ps = ", ".join(f"{k}={v:g}" for k, v in self.params.items())
        dom = "" if self.domain == (-math.inf, math.inf) else f", domain={self.domain}"
        return f"Law({self.name!r}: f(x) = {self.f}{', ' + ps if ps else ''}{dom})"

    def __reduce__(self):  # picklable for process pools (lambdified callables are rebuilt)
        return (_rebuild, (str(self.symbolic), self.domain, self.name, self.params))


def _rebuild(text: str, domain, name, params) -> Law:
    return Law(text, domain=domain, name=name, **params)


def as_law(law: "Law | str | sp.Expr", **params: float) -> Law:
    """Accept a Law, a catalog name or an expression wherever a law is expected."""
    if isinstance(law, Law):
        return law.with_params(**params) if params else law
    return Law(law, **params)
