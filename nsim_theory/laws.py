"""The one type for a force-extension law f(x): x is the extension, f the tension.

A :class:`Law` is built once from a sympy expression (or a string, or a catalog name)
and serves all three sides of the library: the symbolic side (``law.f``, ``law.odd``,
derivatives, energy), the exact side (``law.mp``: mpmath callables) and the fast side
(``law.np``: vectorised numpy callables).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Callable

import mpmath
import numpy as np
import sympy as sp

from .catalog import CATALOG, polynomial_expression
from .calculus import classical_diff
from .domain import law_domain, one_sided
from .errors import LawError, NotMonotonicError, ParseError
from .forms import (Bounded, Form, bind_mpmath, bind_numpy, bounded, form_of, is_zero, mp_number, mp_value,
                    signed_symbols, sup_numeric)
from .magnitudes import NumberRefused, check_formed_numbers, number_text_problem, short
from .parsing import X, parse_law_expression

__all__ = ["Law", "NumericView", "X", "as_law", "clear_shape_caches"]

_parse = lru_cache(maxsize=1024)(parse_law_expression)   # parsing is pure: once per string
_CALLABLES = ("f", "df", "d2f", "odd", "dodd", "d2odd", "energy")


def _exact(name: str, value: float | int | str | sp.Expr) -> sp.Expr:
    """The value of parameter ``name`` as an exact sympy number (0.1 means 1/10, as typed); a
    :class:`LawError` if it is not a number or not one float64 can carry (``"1e400"``, ``10**5000``,
    the subnormal ``5e-324``), checked on its text or its integers before anything converts it."""
    if isinstance(value, bool) or not (isinstance(value, (int, float, str)) or getattr(value, "is_number", False)):
        raise LawError(f"parameter values must be numbers, got {name}={short(repr(value), 60)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise LawError(f"parameter values must be finite, got {name}={value!r}")
    parts = value.split("/", 1) if isinstance(value, str) else ()   # as text: Fraction would form 10**999999999
    problem = next(filter(None, map(number_text_problem, parts)), None)
    if problem:
        raise LawError(f"parameter {name}: {problem}")
    try:
        exact = value if isinstance(value, sp.Basic) else sp.Rational(value if isinstance(value, int) else str(value))
    except (TypeError, ValueError, ZeroDivisionError):
        raise LawError(f"parameter {name}: {short(repr(value), 60)} is not a number") from None
    try:
        check_formed_numbers(exact, f"parameter {name} is")
    except NumberRefused as exc:
        raise LawError(f"{exc}; a law holds only numbers float64 can carry") from None
    return exact


@lru_cache(maxsize=256)
def _sup_limit(piece: sp.Expr, end: sp.Expr, symbols: tuple, signs: tuple):
    """lim f(x) as x -> end from below, the parameters as symbols of their signs (time limited)."""
    rep = dict(zip(symbols, signs))
    back = {v: k for k, v in rep.items() if isinstance(v, sp.Symbol)}
    signed, end_s = piece.xreplace(rep), sp.sympify(end).xreplace(rep)
    from .shape_cache import EXPR, STR, cached_step, optional, record

    def compute():
        got = bounded(lambda: sp.limit(signed, X, end_s, "-"), seconds=2.0, what="sup f (limit)")
        return got, got.ok
    got = cached_step("sup", (signed, end_s), compute, record(Bounded, value=optional(EXPR), note=STR))
    if got.ok and got.value.has(sp.Limit):
        return type(got)(None, "sup f: sympy gave no limit")
    return got if not got.ok else type(got)(got.value.xreplace(back))


class _Callables:
    """``law.np`` / ``law.mp``: each callable compiled on first use (then an attribute)."""

    def __init__(self, law: "Law", module: str) -> None:
        self._law, self._module = law, module

    def __getattr__(self, which: str) -> Callable:
        if which.startswith("_") or which not in _CALLABLES:
            raise AttributeError(which)
        fn = self._law._lambdify(which, self._module)
        setattr(self, which, fn)
        return fn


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


@dataclass(frozen=True, eq=False)
class NumericView:
    """A law as the numeric side works on it: its shape (the expression with the parameters as
    symbols, shared by every law of a family) and the parameter values that make it this law.

    :mod:`nsim_theory.numeric`, :mod:`nsim_theory.exact` and :mod:`nsim_theory.existence` read a
    law through this record (:attr:`Law.numeric_view`) and the law's public attributes.
    """

    key: tuple                       # (f, domain): equal for equal laws, the key of every cache over laws
    form: Form                       # the symbolic side of f with the parameters as symbols
    symbols: tuple[sp.Symbol, ...]   # the parameters as symbols, sorted by name
    exact: tuple[sp.Expr, ...]       # their values, exact as typed (0.1 is 1/10)
    floats: tuple[float, ...]        # their values as floats
    signs: tuple                     # per parameter a symbol of its value's sign (or 0), for sympy
    right: sp.Expr                   # the branch of f just right of x = 0, parameters as symbols
    left: sp.Expr                    # the branch just left of x = 0
    k0: sp.Expr                      # f'(0) of the right branch, parameters as symbols
    k0_exact: sp.Expr                # f'(0) with the values put in

    @property
    def values(self) -> dict:
        """Parameter symbol -> exact value."""
        return dict(zip(self.symbols, self.exact))

    def branch(self, side: int) -> sp.Expr:
        """The branch just right (``side=+1``) or left (``-1``) of x = 0, parameters as symbols."""
        return self.right if side > 0 else self.left

    def substitute(self, expr: sp.Expr) -> sp.Expr:
        """A parameter-symbolic expression with the exact values put in."""
        return expr.xreplace(self.values) if self.symbols else expr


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
        If the expression is malformed, it or a parameter holds a number float64 cannot carry
        (:mod:`nsim_theory.magnitudes`), a parameter is missing, f(0) != 0, f'(0) <= 0, f' jumps at 0,
        or f is not increasing in tension (x > 0).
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
            symbolic = _parse(text)
            domain = entry.domain if domain is None else domain
            name = entry.name if name is None else name
            params = values
        elif isinstance(expr, str):
            symbolic = _parse(expr)
        elif isinstance(expr, sp.Expr):
            try:                            # before anything evaluates or prints it
                check_formed_numbers(expr, "the expression holds")
            except NumberRefused as exc:
                raise ParseError(f"{exc}; a law holds only numbers float64 can carry") from None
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
        names = sorted(free)
        #: the parameters as symbols, and their values exact (as typed) and as floats
        self._symbols: tuple[sp.Symbol, ...] = tuple(free[k] for k in names)
        self._exact: tuple[sp.Expr, ...] = tuple(_exact(k, params[k]) for k in names)
        self.params: dict[str, float] = {k: float(self._exact[names.index(k)]) for k in params}
        self._floats: tuple[float, ...] = tuple(float(v) for v in self._exact)
        self._values: dict = dict(zip(self._symbols, self._exact))
        self._form: Form = form_of(symbolic, self._symbols)
        lo, hi = (-math.inf, math.inf) if domain is None else (float(domain[0]), float(domain[1]))
        if not lo < 0 < hi:
            raise LawError(f"the domain must contain x = 0 in its interior, got ({lo}, {hi})")
        #: the domain as given (None: the natural domain of f, inferred by nsim_theory.domain)
        self._given_domain = None if domain is None else (lo, hi)
        self.domain: tuple[float, float]
        self.domain, self._ends = law_domain(symbolic, self._symbols, self._exact, self._given_domain)
        self.name: str = name if name is not None else str(symbolic)
        #: symbolic steps that were skipped (time limit, sympy failure) and the fallback taken
        self.notes: list[str] = []
        self.validation: ValidationReport = self._validate()

    # ----------------------------------------------------------------- symbolic side
    def _num(self, expr: sp.Expr) -> sp.Expr:
        """A parameter-symbolic expression with the exact parameter values put in."""
        return expr.xreplace(self._values) if self._values else expr

    @cached_property
    def f(self) -> sp.Expr:
        """f(x) with the parameter values (exact as typed: 0.1 is 1/10)."""
        return self._num(self.symbolic)

    @cached_property
    def df(self) -> sp.Expr:
        """f'(x): the linear stiffness of the prestrained two-spring model (SI Eq. 6)."""
        return self._num(self._form.df)

    @cached_property
    def d2f(self) -> sp.Expr:
        return self._num(self._form.d2f)

    @cached_property
    def odd(self) -> sp.Expr:
        """The odd part f~(x) = (f(x) - f(-x))/2: the reference probe curve F_ref (SI Eq. 5)."""
        return self._num(self._form.odd)

    @cached_property
    def dodd(self) -> sp.Expr:
        """f~'(x) = k_nl(x), the nonlinear differential stiffness (SI Eq. 7)."""
        return self._num(self._form.dodd)

    @cached_property
    def d2odd(self) -> sp.Expr:
        return self._num(self._form.d2odd)

    @cached_property
    def _signs(self) -> tuple:
        return tuple(signed_symbols(self._symbols, self._floats).values())

    @cached_property
    def energy(self) -> sp.Expr:
        """The spring energy E(x) = integral of f from 0 to x, real on each side of 0.

        Integrated piece by piece with the parameters as symbols (of their values' signs),
        then the values put in; a ``log(a)`` whose argument is negative on a side is
        rewritten ``log(-a)`` (the constant i*pi cancels in E(x) - E(0)), so the numpy
        callable stays real where sympy's antiderivative would not. Where sympy finds no
        antiderivative within its time limit, E is the unevaluated integral (numpy and
        mpmath callables then integrate numerically) and :attr:`notes` says so.
        """
        sides = {}
        for side in (+1, -1):
            piece = self._branch_symbolic(side)
            form = form_of(piece, self._symbols)
            got = form.antiderivative(self._signs)
            if not got.ok:
                self.notes.append(f"{got.note}; E(x) is integrated numerically")
                t = sp.Dummy("t", real=True)
                return sp.Integral(self.f.subs(X, t), (t, 0, X))
            anti = self._num(got.value.xreplace({v: k for k, v in zip(self._symbols, self._signs)
                                                 if isinstance(v, sp.Symbol)}))
            probe = sp.Rational(side, 10**12)
            anti = anti.replace(lambda e: isinstance(e, sp.log) and bool(e.args[0].subs(X, probe) < 0),
                                lambda e: sp.log(-e.args[0]))
            at0 = anti.subs(X, 0)
            if not at0.is_finite:
                at0 = sp.limit(anti, X, 0, "+" if side > 0 else "-")
            sides[side] = anti - at0
        if sides[1] == sides[-1]:
            return sides[1]
        return sp.Piecewise((sides[1], X >= 0), (sides[-1], True))

    def branch(self, side: int = +1) -> sp.Expr:
        """The expression of f valid just right (``side=+1``) or left (``-1``) of x = 0.

        For a Piecewise law this picks the piece whose condition holds at x = ±1e-12;
        for any other law it is ``f`` itself.
        """
        return self._num(self._branch_symbolic(side))

    def _branch_symbolic(self, side: int) -> sp.Expr:
        """:meth:`branch` with the parameters still symbols."""
        got = self.__dict__.setdefault("_branches", {}).get(side)
        if got is not None:
            return got
        expr = self.symbolic
        if expr.has(sp.Piecewise):
            probe = sp.Rational(side, 10**12)
            f = sp.piecewise_fold(expr)
            if isinstance(f, sp.Piecewise):
                for piece, cond in f.args:
                    c = cond.subs(X, probe)
                    if not isinstance(c, (bool, sp.logic.boolalg.BooleanAtom)):
                        c = self._num(c)   # a condition on the parameters: decide it with their values
                    if bool(c):
                        expr = piece
                        break
                else:
                    raise LawError(f"no piece of {self.f} is defined at x = {float(probe):g}")
            else:
                expr = f
        self._branches[side] = expr
        return expr

    @property
    def k0(self) -> float:
        """Linear stiffness of the unstressed spring, f'(0)."""
        return float(self._k0)

    @cached_property
    def _k0(self) -> sp.Expr:
        return self._num(self._k0_symbolic)

    @cached_property
    def _k0_symbolic(self) -> sp.Expr:
        return form_of(self._branch_symbolic(+1), self._symbols).df0

    @property
    def odd_domain(self) -> tuple[float, float]:
        """Where f~ is defined: the largest interval symmetric about 0 inside the domain."""
        m = min(-self.domain[0], self.domain[1])
        return (-m, m)

    @cached_property
    def _domain_exact(self) -> tuple[sp.Expr, sp.Expr]:
        """The exact numbers the domain's ends stand for (pi/2 for tan, whose hi is the float below)."""
        return self._ends if isinstance(self._ends, tuple) else self._ends.exact

    def exact_end(self, which: str = "hi") -> sp.Expr:
        """The exact number an end of the domain stands for: ``"hi"`` (``domain[1]``), ``"lo"``
        (``domain[0]``) or ``"odd"`` (``odd_domain[1]``); pi/2 for tan(x), whose float end
        1.5707963267948966 lies just below it; +-oo where unbounded. The one place every route
        takes a finite end from (the float end is the exact one only where it is rational)."""
        ends = {"hi": self.domain[1], "lo": self.domain[0], "odd": self.odd_domain[1]}
        if which not in ends:
            raise ValueError(f"which must be 'hi', 'lo' or 'odd', got {which!r}")
        if which == "lo":
            return self._domain_exact[0] if math.isfinite(self.domain[0]) else -sp.oo
        return self._end_exact(ends[which])

    def mp_end(self, which: str = "hi") -> mpmath.mpf:
        """:meth:`exact_end` as an mpmath number at the working precision (+-inf where unbounded)."""
        v = self.exact_end(which)
        if v.is_infinite:
            return mpmath.inf if v.is_extended_positive else mpmath.ninf
        return mp_value(v)

    def _end_exact(self, end: float) -> sp.Expr:
        """The exact number that a float end of the domain or of the odd domain stands for
        (pi/2 for tan's 1.5707963267948966; the float itself where no other is known)."""
        if math.isinf(end):
            return sp.oo if end > 0 else -sp.oo
        if end == self.domain[1]:
            return self._domain_exact[1]
        if end == -self.domain[0]:
            return -self._domain_exact[0]
        return sp.Rational(end)

    @cached_property
    def sigma_max(self) -> float:
        """Supremum of the tension f on the domain (the largest stress NSIM can see).

        The domain is the open interval up to the exact end that ``domain[1]`` stands for
        (pi/2 for tan, whose float end lies just below it): sup f there is the limit of f at
        that end, +inf at a pole, and every route reaches stresses up to it (they solve near
        the end in the distance to it). Where an end of the natural domain is not recognised
        as an exact number, the domain ends at its float (rounded inside the break, so f is
        finite there) and sigma_max is f at that float: a finite value, which every route
        refuses stresses beyond (DomainError, status BEYOND_RANGE).

        The limit is taken by sympy with the parameters as symbols of their signs (time
        limited); failing that, from the values of f near the end (:attr:`notes` says so).
        """
        hi = self.domain[1]
        # the end as a parameter when it is one's value (the worm-like chain's L): one limit per family
        end = next((s for s, v in zip(self._symbols, self._floats) if v == hi), None) or self._end_exact(hi)
        got = _sup_limit(self._branch_symbolic(+1), end, self._symbols, self._signs)
        return self._sup_value(got, "sup f", lambda: sup_numeric(self.mp.f, self.domain[1]))

    def _sup_value(self, got, what: str, fallback: Callable[[], float]) -> float:
        """The float of a :func:`_sup_limit` result (inf for an infinite limit), else ``fallback()``
        with a note."""
        if got.ok:
            value = self._num(got.value)
            # at 60 digits: f at the float below a pole loses ~log10(f) of them (sympy's float()
            # of tan there is wrong in the 7th digit); sympy may leave f at a float end
            # unevaluated, finite but not known to be (x + 3*tan(exp(x/sqrt(2)) - 1): 3.2e16)
            number = sp.N(value, 60)
            if value.is_finite or number.is_Float:
                return float(number)
            if value in (sp.oo, sp.zoo) or value.is_infinite:
                return math.inf
        self.notes.append(f"{got.note or what + ': sympy gave no limit'}; {what} taken from values near the end")
        return fallback()

    @cached_property
    def compression_max(self) -> float:
        """Supremum of the compressive force -f on the domain's x < 0 side: the limit at its lower
        end (+inf at a pole or where f falls without bound), as :attr:`sigma_max` for tension.
        With it, a node of z bonds cannot balance a load above z * max(sigma_max,
        compression_max) (:mod:`lattice.probes` skips such forces)."""
        lo = self.domain[0]
        end = next((s for s, v in zip(self._symbols, self._floats) if v == lo), None)
        end = -(end if end is not None else self._end_exact(lo))
        mirrored = -self._branch_symbolic(-1).xreplace({X: -X})       # -f(-y), y -> -lo from below
        got = _sup_limit(mirrored, end, self._symbols, self._signs)
        return self._sup_value(got, "sup -f", lambda: sup_numeric(lambda y: -self.mp.f(-y), -lo))

    @cached_property
    def numeric_view(self) -> NumericView:
        """The law as the numeric side works on it: shape and values (:class:`NumericView`)."""
        return NumericView(self._key(), self._form, self._symbols, self._exact, self._floats, self._signs,
                           self._branch_symbolic(+1), self._branch_symbolic(-1), self._k0_symbolic, self._k0)

    # ----------------------------------------------------------------- callables
    @cached_property
    def np(self) -> "_Callables":
        """Vectorised numpy callables ``f, df, d2f, odd, dodd, d2odd, energy`` of x (built on first use)."""
        return _Callables(self, "numpy")

    @cached_property
    def mp(self) -> "_Callables":
        """mpmath callables (precision set by ``mpmath.mp``) ``f, df, d2f, odd, dodd, d2odd, energy``
        (built on first use; parameters exact at the working precision)."""
        return _Callables(self, "mpmath")

    def _lambdify(self, which: str, module: str) -> Callable:
        if which == "energy":
            return self._energy_callable(module)
        expr = self._form.derived(which)
        fn = self._form.compiled(expr, module)
        def doc() -> str:   # formatted when read (printing costs more than a first F_eff)
            return f"{which}(x) = {getattr(self, which)}"
        if module == "numpy":
            return bind_numpy(fn, self._floats, expr, doc)
        return bind_mpmath(fn, self._exact, doc)

    def _energy_callable(self, module: str) -> Callable:
        expr = self.energy
        if isinstance(expr, sp.Integral):   # no antiderivative: integrate numerically
            f = self.mp.f if module == "mpmath" else self.np.f
            if module == "mpmath":
                return lambda x: mpmath.quad(f, [0, x])
            nodes, weights = np.polynomial.legendre.leggauss(40)

            def energy(x):
                x = np.asarray(x, dtype=float)
                t = (nodes[:, None] + 1) / 2 * x.ravel()[None, :]
                return ((weights[:, None] * f(t)).sum(axis=0) * x.ravel() / 2).reshape(x.shape)
            return energy
        fn = sp.lambdify(X, expr, modules=module)
        if module == "numpy" and not expr.has(X):
            const = fn(0.0)
            return lambda x, _c=const: np.full(np.shape(x), _c, dtype=float)
        fn.__doc__ = f"energy(x) = {expr}"
        return fn

    # ----------------------------------------------------------------- validation
    def _validate(self) -> ValidationReport:
        for side in (+1, -1):
            f0 = self._branch_symbolic(side).subs(X, 0)
            if f0 != 0 and not is_zero(self._num(f0)):
                raise LawError(f"f(0) = {self._num(f0)} for f(x) = {self.f}: a force-extension law has "
                               "f(0) = 0 (subtract the constant)")
        slopes_sym = [form_of(self._branch_symbolic(s), self._symbols).df0 for s in (+1, -1)]
        slopes = [self._num(s) for s in slopes_sym]
        with mpmath.workdps(30):
            vals = [mp_number(s) for s in slopes]
        if not all(v is not None and mpmath.isfinite(v) for v in vals) or not vals[0] > 0:
            raise LawError(f"f'(0) = {slopes[0]} for f(x) = {self.f}: the unstressed stiffness must be "
                           "positive and finite")
        if slopes_sym[0] != slopes_sym[1] and not is_zero(slopes[0] - slopes[1]):
            raise LawError(f"f' jumps at x = 0 (f'(0+) = {slopes[0]}, f'(0-) = {slopes[1]}): "
                           "k_lin and k0 would start from different k0")
        if self.f.has(sp.Abs, sp.Min, sp.Max, sp.sign, sp.Heaviside):
            # a Min, Max or Abs switching at 0 hides a jump of f' inside one branch (sympy's f'(0) is the mean)
            sides = [classical_diff(one_sided(self.branch(s), s)).subs(X, 0) for s in (+1, -1)]
            if sides[0] != sides[1] and not is_zero(sides[0] - sides[1]):
                raise LawError(f"f' jumps at x = 0 (f'(0+) = {sides[0]}, f'(0-) = {sides[1]}): "
                               "k_lin and k0 would start from different k0")
        if all(map(math.isinf, self.domain)) and not self.symbolic.has(sp.Piecewise):
            proved, note = self._form.proved_increasing(self._signs)
            if note:
                self.notes.append(f"{note}; f' checked on a grid instead")
            if proved:
                return ValidationReport("symbolic", 0)
        return self._check_monotonic()

    def _check_monotonic(self) -> ValidationReport:
        """f' > 0 in tension (raise) and in compression (note) on a grid: float64 first,
        mpmath at 30 digits for every point float64 cannot decide (tiny, negative, not finite)."""
        grid = self._check_grid()
        with np.errstate(all="ignore"):
            try:
                fast = np.asarray(self.np.df(grid.copy()), dtype=float)
            except (ZeroDivisionError, ValueError, TypeError, OverflowError):
                fast = np.full(grid.shape, np.nan)
        if fast.shape != grid.shape:
            fast = np.broadcast_to(fast, grid.shape)
        # +inf: f' overflowed float64 upwards, positive (mpmath would need an exponent of
        # 10^400000 digits for sinh(exp(x**2)) at x = 1e3, and hang)
        unsure = ~((np.isfinite(fast) & (fast > 1e-200)) | (fast == np.inf))
        compression_note = ""
        with mpmath.workdps(30):
            df = self.mp.df
            for x, quick in zip(grid[unsure], fast[unsure]):
                if quick == -np.inf:      # overflowed downwards: negative, and mpmath could hang
                    value = mpmath.mpf("-inf")
                    if x > 0:
                        raise NotMonotonicError(f"f(x) = {self.f} is not increasing in tension: "
                                                f"f'({x:.6g}) is below -1e308")
                    compression_note = compression_note or (
                        f"f'({x:.6g}) < -1e308: f decreases in compression (allowed in 1D NSIM, "
                        "refused as a network spring)")
                    continue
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
        return Law(self.symbolic, domain=self._given_domain, name=self.name, **{**self.params, **params})

    def _key(self) -> tuple:
        key = self.__dict__.get("_key_cache")
        if key is None:     # once: the plan cache and every lru_cache over laws hash it
            key = self.__dict__["_key_cache"] = (self.f, self.domain)
        return key

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Law) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        ps = ", ".join(f"{k}={v:g}" for k, v in self.params.items())
        dom = "" if self.domain == (-math.inf, math.inf) else f", domain={self.domain}"
        return f"Law({self.name!r}: f(x) = {self.f}{', ' + ps if ps else ''}{dom})"

    def __reduce__(self):  # picklable for process pools (lambdified callables are rebuilt)
        return (_rebuild, (str(self.symbolic), self._given_domain, self.name, self.params))


def _rebuild(text: str, domain, name, params) -> Law:
    return Law(text, domain=domain, name=name, **params)


def as_law(law: "Law | str | sp.Expr", **params: float) -> Law:
    """Accept a Law, a catalog name or an expression wherever a law is expected."""
    if isinstance(law, Law):
        return law.with_params(**params) if params else law
    return Law(law, **params)


def clear_shape_caches() -> None:
    """Forget this module's per-shape caches (parsed strings, limits of sup f): a cold start, for benchmarks."""
    _parse.cache_clear()
    _sup_limit.cache_clear()
