"""The float64 kernels of a law (f, f' - k0, f'', f~, f~' - k0, f~'' and their forms in the
distance to a finite domain end): candidate forms by rewriting, compiled once per law shape."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Any, Callable

import numpy as np
import sympy as sp
from sympy.codegen.rewriting import optimize, optims_c99

from ..calculus import NUMPY_MODULES, classical_diff
from ..forms import abstract_numbers, bounded
from ..kinks import first_kinks
from ..laws import Law, X
from ..shape_cache import EXPR, STR, cached_step, list_of, tuple_of
from .edge import stable_near_zero
from .horner import horner

__all__ = ["Kernel", "KernelForms", "float64_callable", "bind", "candidate_forms", "rewrites", "kernel_forms",
           "edge_kernel_forms", "kernel_exprs", "side_exprs", "edge_exprs", "clear_shape_caches"]


@dataclass
class Kernel:
    """A float64 kernel with its Taylor blend: taylor(x) below ``switch``, direct above.

    ``error`` (max relative error against 90-digit mpmath on the calibration grid, times a
    safety factor) is measured on first use: only error estimates need it.
    """

    name: str
    direct: Callable
    taylor: np.ndarray | None
    switch: float
    _error: float | None = None       # given, or measured by ``measure`` on first use
    source: str = ""
    measure: Callable[["Kernel"], float] | None = None

    grid: np.ndarray | None = None    # where the error was measured, and the error there
    _local: np.ndarray | None = None

    @property
    def error(self) -> float:
        if self._error is None:
            self._error, self._local = self.measure(self) if self.measure is not None else (math.inf, None)
        return self._error

    def error_at(self, x: np.ndarray) -> np.ndarray:
        """The kernel's error bound for arguments x: the largest (safety-scaled) error measured
        on the grid up to 4x (so exp(mu x) near overflow does not count against small x; an
        error near 0 counts everywhere above it)."""
        worst = self.error
        if self._local is None or self.grid is None:
            return np.full(np.shape(x), worst)
        env = np.maximum.accumulate(self._local)
        i = np.searchsorted(self.grid, 4 * np.asarray(x, dtype=float), side="right") - 1
        return np.where(i >= 0, env[np.clip(i, 0, env.size - 1)], env[0])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.taylor is None or self.switch <= 0:
            return self.direct(x)
        out = self.direct(x)
        small = x < self.switch
        if np.any(small):
            out[small] = horner(self.taylor, x[small])
        return out


def float64_callable(expr: sp.Expr, params: tuple = ()) -> Callable:
    """A float64 callable ``fn(x, *params)`` of expr (arrays in, arrays out)."""
    fn = sp.lambdify((X, *params), expr, modules=NUMPY_MODULES, dummify=True)
    if not expr.has(X):
        def const(x, *p, _fn=fn):
            return np.full(np.shape(x), float(_fn(0.0, *p)))
        return const

    def wrapped(x, *p, _fn=fn):
        return np.asarray(_fn(x, *p), dtype=np.result_type(x, float))
    wrapped.__doc__ = f"{expr}"
    return wrapped


def bind(fn: Callable, values: tuple) -> Callable:
    """fn(x, *params) with the parameters fixed."""
    if not values:
        return fn
    return lambda x, _fn=fn, _v=values: _fn(x, *_v)


#: the value of the kernel rewrites: the forms (expr itself first) and the notes on rewrites skipped
_REWRITES = tuple_of(list_of(EXPR, min_len=1), list_of(STR))


def candidate_forms(expr: sp.Expr) -> tuple[list[sp.Expr], list[str]]:
    """:func:`rewrites` of expr, kept on disk between processes (:mod:`nsim_theory.shape_cache`)."""
    def compute():
        forms, notes = rewrites(expr)
        return (forms, notes), not notes
    return cached_step("rewrites", (expr,), compute, _REWRITES)


def rewrites(expr: sp.Expr) -> tuple[list[sp.Expr], list[str]]:
    """Algebraically equal forms of expr, cheapest first, to be tried against mpmath; and
    notes on the rewrites skipped.

    The rewrites see the expression with its numbers replaced by symbols
    (:func:`~nsim_theory.forms.abstract_numbers`) and each runs under a time limit, so
    their cost is that of the expression's shape, whatever digits its numbers have.
    """
    out = [expr]
    notes: list[str] = []
    shape, back = abstract_numbers(expr)

    def add(e):
        if e is not None:
            e = e.xreplace(back) if back else e
            if all(e != o for o in out):
                out.append(e)

    def rewrite(what, fn):
        got = bounded(fn, seconds=2.0, what=f"kernel rewrite ({what})")
        if got.ok:
            add(got.value)
        elif "sympy could not" not in got.note:   # a rewrite sympy cannot do is simply not a candidate
            notes.append(got.note)

    if sp.count_ops(shape) > 200:
        return out, [f"kernel rewrites of a {sp.count_ops(shape)}-operation expression: skipped"]
    rewrite("expm1/log1p", lambda: optimize(shape, optims_c99))
    if shape.is_polynomial(X):
        rewrite("Horner", lambda: sp.horner(sp.expand(shape), X))
    elif sp.count_ops(shape) < 60 and shape.is_rational_function(X):
        def cancelled():
            c = sp.cancel(shape)
            n, d = sp.fraction(c)
            return sp.horner(sp.expand(n), X) / sp.horner(sp.expand(d), X) if n.is_polynomial(X) else c
        rewrite("cancel", cancelled)
    elif sp.count_ops(shape) < 60:
        rewrite("cosh", lambda: optimize(sp.simplify(shape.rewrite(sp.cosh)), optims_c99))
    return out, notes


@dataclass
class KernelForms:
    """One kernel of a law shape: its candidate forms as functions of (x, *parameters), each
    compiled (float64) on first use, and its mpmath reference, compiled on first use: a
    shape whose choice of form comes from the disk cache compiles only the chosen form."""

    expr: sp.Expr
    params: tuple
    forms: list[sp.Expr]
    notes: list[str]
    best: int | None = None    # index of the form chosen by the first law of this shape
    lock: Any = field(default_factory=threading.Lock)
    _fns: dict = field(default_factory=dict)

    @cached_property
    def mp(self) -> Callable:
        return sp.lambdify((X, *self.params), self.expr, modules="mpmath", dummify=True)

    def source(self, i: int) -> str:
        """Form i as text (printed once)."""
        key = ("source", i)
        if key not in self._fns:
            self._fns[key] = str(self.forms[i])
        return self._fns[key]

    def candidate(self, i: int) -> Callable | None:
        """Form i compiled for numpy, None where numpy cannot print it (not a candidate)."""
        if i not in self._fns:
            try:
                self._fns[i] = float64_callable(self.forms[i], self.params)
            except Exception:
                self._fns[i] = None
        return self._fns[i]


@lru_cache(maxsize=512)
def kernel_forms(expr: sp.Expr, params: tuple) -> KernelForms:
    forms, notes = candidate_forms(expr)
    return KernelForms(expr, params, list(forms), notes)


@lru_cache(maxsize=512)
def edge_kernel_forms(expr: sp.Expr, params: tuple) -> KernelForms:
    """The forms of an edge kernel (in y = end - x): those of its rewrite without cancellation
    at y = 0 (:func:`.edge.stable_near_zero`) first, then those of expr as written; the mpmath
    reference is expr as written (90 digits absorb its cancellation on the grid)."""
    stable = stable_near_zero(expr)
    if stable == expr:
        return kernel_forms(expr, params)
    forms, notes = candidate_forms(stable)
    plain, more = candidate_forms(expr)
    forms = list(forms) + [f for f in plain if all(f != g for g in forms)]
    return KernelForms(expr, params, forms, list(notes) + [n for n in more if n not in notes])


@lru_cache(maxsize=256)
def kernel_exprs(fR: sp.Expr, fL: sp.Expr, k0: sp.Expr) -> dict[str, sp.Expr]:
    """The six kernels of the chain from the two branches (parameters as symbols)."""
    odd = (fR - fL.subs(X, -X)) / 2
    return {
        "f": fR, "D": classical_diff(fR) - k0, "d2f": classical_diff(fR, 2),
        "odd": odd, "G": classical_diff(odd) - k0, "d2odd": classical_diff(odd, 2),
    }


def side_exprs(law: Law) -> tuple[sp.Expr, sp.Expr, float, float]:
    """The expressions the kernels use right and left of 0 (parameters as symbols), and how
    far from 0 the law's branches there are f (inf: on the whole domain).

    A Piecewise law is worked on through its branches at 0 (sympy rewrites and inverts a
    branch, not a Piecewise), which are f itself only where their pieces are selected:
    ``x + Piecewise((x, x >= 1), (1, True))`` switches at x = 1, and its branch at 0 used
    beyond would give F_eff(3) = 4.486 (the truth is 5.565). Where a branch stops before
    the end of the domain the kernels take the whole f; the Taylor blends, which describe the
    branches, are used only below where they stop (the caller caps them), the weak series not.
    """
    fR, fL = law.numeric_view.right, law.numeric_view.left
    lo, hi = law.domain
    # Min, Max, Abs, sign, Heaviside (and Piecewise) switching away from 0 (nsim_theory.kinks)
    right, left = first_kinks(law)
    if law.symbolic.has(sp.Piecewise) and not _switches_at_0_only(law.symbolic):
        right, left = min(right, _branch_extent(law.f, +1)), min(left, _branch_extent(law.f, -1))
    if right >= hi and left >= min(-lo, hi):
        return fR, fL, math.inf, math.inf
    return law.symbolic, law.symbolic, right, left


def _switches_at_0_only(expr: sp.Expr) -> bool:
    """Whether every Piecewise condition in expr is x <, <=, >, >= 0 (or True): the catalog's
    tension/compression laws, decided without sympy's sets."""
    zero_x = {X, sp.Integer(0)}
    return all(c is sp.true or (isinstance(c, sp.core.relational.Relational) and {c.lhs, c.rhs} == zero_x)
               for pw in expr.atoms(sp.Piecewise) for _, c in pw.args)


@lru_cache(maxsize=512)
def _branch_extent(f: sp.Expr, side: int) -> float:
    """How far from 0 on ``side`` the piece of f (numbers in) selected just beside 0 stays
    selected (inf: on the whole half line; 0 where sympy cannot tell)."""
    f = sp.piecewise_fold(f)
    if not isinstance(f, sp.Piecewise):
        return 0.0 if f.has(sp.Piecewise) else math.inf
    probe = sp.Rational(side, 10**12)
    half = sp.Interval.open(0, sp.oo) if side > 0 else sp.Interval.open(-sp.oo, 0)

    def extent() -> float:
        taken = sp.S.EmptySet            # where an earlier piece is selected
        for _, cond in f.args:
            where = _condition_set(cond)
            if bool(cond.subs(X, probe)):
                rest = sp.Complement(half, sp.Complement(where, taken))   # where another piece is
                if rest.is_empty:
                    return math.inf
                return float(rest.inf) if side > 0 else float(-rest.sup)
            taken = sp.Union(taken, where)
        return 0.0
    got = bounded(extent, seconds=2.0, what="the pieces of a Piecewise law (as_set)")
    return got.value if got.ok else 0.0


def _condition_set(cond) -> sp.Set:
    """The real x where a Piecewise condition holds; ``x >= c`` and the like without sympy's solver."""
    if cond is sp.true:
        return sp.S.Reals
    if isinstance(cond, sp.core.relational.Relational) and cond.lhs == X and cond.rhs.is_number:
        c = cond.rhs
        return {">=": sp.Interval(c, sp.oo), ">": sp.Interval.open(c, sp.oo), "<=": sp.Interval(-sp.oo, c),
                "<": sp.Interval.open(-sp.oo, c)}.get(cond.rel_op) or cond.as_set()
    return cond.as_set()


def edge_exprs(law: Law, exprs: dict[str, sp.Expr], names: tuple, end: float,
               which: str) -> tuple[dict, tuple, tuple, tuple]:
    """The kernels ``names`` in y = end - x, with the parameters they take; ``end`` is the
    float of the law's end ``which`` (``"hi"`` or ``"odd"``, as :meth:`~nsim_theory.laws.Law.exact_end`).

    Near a pole the cancellation in ``end - (end - y)`` must happen symbolically: when the
    end is a parameter's value (the worm-like chain's L) it is that symbol; for a law without
    parameters the exact end; otherwise the kernels get the law's exact values first (one
    set of forms per law).
    """
    view = law.numeric_view
    sym = next((s for s, v in zip(view.symbols, view.floats) if v == end), None)
    if sym is not None:   # the same for every law of the shape: substituted once
        return ({k + "_e": _in_distance_to(exprs[k], sym) for k in names}, view.symbols, view.floats, view.exact)
    e_end = law.exact_end(which)    # pi/2 for tan: tan(pi/2 - y) is cot(y), no cancellation left
    if not view.symbols:
        return {k + "_e": exprs[k].subs(X, e_end - X) for k in names}, (), (), ()
    return {k + "_e": view.substitute(exprs[k]).subs(X, e_end - X) for k in names}, (), (), ()


@lru_cache(maxsize=512)
def _in_distance_to(expr: sp.Expr, end: sp.Symbol) -> sp.Expr:
    """expr in y = end - x, the end a parameter symbol."""
    return expr.subs(X, end - X)


def clear_shape_caches() -> None:
    """Forget this module's per-shape caches (forms, kernel expressions, edge forms): a cold start,
    for benchmarks."""
    for cached in (kernel_forms, kernel_exprs, edge_kernel_forms, _in_distance_to):
        cached.cache_clear()
