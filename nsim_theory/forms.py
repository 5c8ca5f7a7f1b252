"""A law's expression with its parameters kept as symbols: the symbolic work, done once.

Why: a fitted parameter (mu = 13.629) substituted as an exact rational makes every later
sympy step (rewrites, integrals, simplification) work with numbers whose size no test
chose, and some of them then grow without bound (``optimize(exp(13629*x/1000) - 1,
optims_c99)`` exhausts 24 GB). Here derivatives, the odd part, rewrites, antiderivatives
and proofs are computed on the expression with the parameters as symbols, once per
expression (cached), so their cost does not depend on the parameter values and every law
of a family shares them. Numbers enter only where something is evaluated: compiled
callables take ``(x, *parameters)`` (:meth:`Form.compiled`), bound to floats for numpy and
to the exact values at the working precision for mpmath (:func:`bind_numpy`,
:func:`bind_mpmath`).

Every step that sympy may not finish (simplify, integrate, limit, rewrites) runs under
:func:`bounded`: a time limit (a CPU-time timer in the main thread; elsewhere the step runs in a
helper thread that is abandoned on time-out), with a fallback chosen by the caller and a
note saying what was skipped.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any, Callable

import mpmath
import numpy as np
import sympy as sp

from .calculus import NUMPY_MODULES, classical_diff
from .parsing import X

__all__ = ["Form", "form_of", "bounded", "Bounded", "OutOfTime", "cpu_alarm", "alarm_limit", "signed_symbols",
           "bind_numpy", "bind_mpmath", "mp_value", "mp_number", "is_zero", "abstract_numbers", "SYMBOLIC_SECONDS"]

#: default time limit of one bounded symbolic step (CPU seconds)
SYMBOLIC_SECONDS = 4.0

#: the clock of every time limit on a symbolic step: this process's CPU time (user + system,
#: ``ITIMER_PROF``), so what sympy is given time to find does not depend on the machine's load
#: (a wall-clock limit on a busy machine cuts off steps that need only a fraction of it)
TIMER, TIMER_SIGNAL = (signal.ITIMER_PROF, signal.SIGPROF) if hasattr(signal, "SIGPROF") else (None, None)


class OutOfTime(BaseException):
    """Raised by the alarm inside a bounded step (BaseException: sympy catches Exception)."""


@dataclass(frozen=True)
class Bounded:
    """The outcome of :func:`bounded`: ``value`` or None, and ``note`` when it was skipped."""

    value: Any
    note: str = ""

    @property
    def ok(self) -> bool:
        return not self.note


def bounded(fn: Callable[[], Any], *, seconds: float = SYMBOLIC_SECONDS, what: str) -> Bounded:
    """Run the symbolic step ``fn()`` for at most ``seconds``; an exception or the time-out
    gives ``Bounded(None, note)``.

    In the main thread a CPU-time timer (:data:`TIMER`) interrupts the step (nested limits keep the tighter
    one and re-arm the outer). Elsewhere signals cannot reach it, so it runs in a daemon
    thread that is abandoned on time-out (it finishes in the background; its result is
    dropped). Steps whose *memory* could blow up are not to be bounded by this: they must
    not be attempted (see :func:`abstract_numbers`).
    """
    if threading.current_thread() is threading.main_thread() and TIMER is not None:
        return _bounded_alarm(fn, seconds, what)
    return _bounded_thread(fn, seconds, what)


def _bounded_alarm(fn, seconds: float, what: str) -> Bounded:
    limit = alarm_limit(seconds)
    try:
        with cpu_alarm(seconds):
            value = fn()
    except OutOfTime:
        return Bounded(None, f"{what}: skipped after {limit:.3g} s CPU")
    except Exception as exc:  # sympy raises many kinds for what it cannot do
        return Bounded(None, f"{what}: sympy could not ({type(exc).__name__}: {str(exc)[:120]})")
    return Bounded(value)


def alarm_limit(seconds: float) -> float:
    """The limit :func:`cpu_alarm` applies: ``seconds``, or less if an enclosing alarm ends sooner."""
    outer_left, _ = signal.getitimer(TIMER)
    return seconds if outer_left <= 0 else min(seconds, outer_left)


@contextmanager
def cpu_alarm(seconds: float):
    """Raise :class:`OutOfTime` (a BaseException: sympy catches Exception) in the main thread
    once the block has used :func:`alarm_limit` CPU seconds (:data:`TIMER`); an enclosing alarm
    is re-armed with what is left of it. Catch it *outside* the block, where the alarm is off.

    After the limit the alarm re-fires every 50 ms: one raised inside a gc callback or a
    ``__del__`` is dropped by Python, and a one-shot timer would leave the step unbounded
    (sympy.diff of tan(x) 31 times is such a step). Those dropped ones are kept from
    ``sys.unraisablehook``: a hook handed one (pytest's) can itself be interrupted by the next alarm.
    """
    outer_left, _ = signal.getitimer(TIMER)
    limit = alarm_limit(seconds)
    start = time.process_time()

    def _raise(signum, frame):
        raise OutOfTime()

    def _hook(unraisable, previous=sys.unraisablehook):
        if not isinstance(unraisable.exc_value, OutOfTime):
            previous(unraisable)

    old_handler, old_hook = signal.signal(TIMER_SIGNAL, _raise), sys.unraisablehook
    sys.unraisablehook = _hook
    signal.setitimer(TIMER, limit, 0.05)
    try:
        yield
    finally:
        for _ in range(3):      # an alarm already delivered may still raise in here: disarm again
            try:
                signal.setitimer(TIMER, 0)
                signal.signal(TIMER_SIGNAL, old_handler)
                break
            except OutOfTime:
                continue
        sys.unraisablehook = old_hook
        if outer_left > 0:
            signal.setitimer(TIMER, max(outer_left - (time.process_time() - start), 1e-6))


def _bounded_thread(fn, seconds: float, what: str) -> Bounded:
    box: dict[str, Any] = {}

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - reported as a note
            box["error"] = exc

    worker = threading.Thread(target=run, daemon=True, name=f"nsim bounded: {what}")
    worker.start()
    worker.join(seconds)
    if worker.is_alive():
        return Bounded(None, f"{what}: skipped after {seconds:.3g} s (abandoned in a helper thread)")
    if "error" in box:
        exc = box["error"]
        return Bounded(None, f"{what}: sympy could not ({type(exc).__name__}: {str(exc)[:120]})")
    return Bounded(box.get("value"))


# ---------------------------------------------------------------------------- numbers
def abstract_numbers(expr: sp.Expr) -> tuple[sp.Expr, dict]:
    """``expr`` with every non-integer number (and integers beyond 1000) replaced by a
    symbol of the same sign, and the map back.

    A rewrite (``optimize``, ``horner``, ``cancel``) on the result costs what it costs on
    the expression's shape, whatever digits the numbers have.
    """
    back: dict[sp.Symbol, sp.Expr] = {}
    table: dict[sp.Expr, sp.Symbol] = {}

    def sym_for(num):
        s = table.get(num)
        if s is None:
            s = sp.Symbol(f"_c{len(table)}", positive=True) if num > 0 else sp.Symbol(f"_c{len(table)}",
                                                                                     negative=True)
            table[num] = s
            back[s] = num
        return s

    def big(e) -> bool:
        if not e.is_Number or e in (sp.S.Half, -sp.S.Half):
            return False
        if e.is_Integer:
            return abs(int(e)) > 1000
        if e.is_Rational:
            return abs(e.p) > 1000 or e.q > 1000
        return e.is_Float

    out = expr.replace(lambda e: isinstance(e, sp.Number) and big(e), sym_for)
    return out, back


def mp_value(v: sp.Expr) -> mpmath.mpf:
    """An exact sympy number as an mpmath number at the current working precision.

    The value passes as binary (sympy's Float is mpmath's mpf underneath), not as a decimal
    string: Python refuses to parse integers of more than 4300 digits, so at the precisions the
    exact route takes near a domain end (``x + 3*tan(exp(x/sqrt(2)) - 1)`` at sigma = 1e150
    asks for ~5000 digits) a string raised TypeError."""
    if v.is_Rational:
        return mpmath.mpf(int(v.p)) / int(v.q)
    x = sp.N(v, mpmath.mp.dps + 10)
    if x.is_Float:
        return mpmath.mpf(x._mpf_)
    re_, im = x.as_real_imag()
    if re_.is_Float or re_.is_zero and im.is_Float:
        return mpmath.mpc(mpmath.mpf(sp.Float(re_)._mpf_), mpmath.mpf(sp.Float(im)._mpf_))
    return mpmath.mpmathify(str(x))


def mp_number(value: sp.Expr):
    """A number expression (no x) as an mpmath number at the working precision, or None."""
    try:
        v = mpmath.mpmathify(sp.N(value, mpmath.mp.dps + 5))
    except (TypeError, ValueError):
        return None
    return v if isinstance(v, mpmath.mpf) else None


def is_zero(value: sp.Expr) -> bool:
    """Whether a number expression (no x) is zero: sympy within a time limit, else 50 digits."""
    if value == 0:
        return True
    got = bounded(lambda: sp.simplify(value) == 0, seconds=1.0, what="zero test")
    if got.ok:
        return bool(got.value)
    with mpmath.workdps(50):
        v = mp_number(value)
    return v is not None and abs(v) < mpmath.mpf(10) ** -45


def signed_symbols(symbols: tuple, values: tuple) -> dict:
    """Each parameter symbol -> a symbol of the same name assumed to have its value's sign
    (or 0), so sympy can decide conditions on it; one cache entry per sign pattern."""
    out = {}
    for s, v in zip(symbols, values):
        if v == 0:
            out[s] = sp.Integer(0)
        else:
            out[s] = sp.Symbol(s.name, positive=True) if v > 0 else sp.Symbol(s.name, negative=True)
    return out


# ---------------------------------------------------------------------------- callables
class _Bound:
    """A compiled callable of x with its parameters fixed. Its docstring (the expression
    with the values put in) is formatted when read: printing a sympy expression costs more
    than a new law's first F_eff may."""

    __slots__ = ("_call", "_doc")

    def __init__(self, call: Callable, doc: "str | Callable[[], str]") -> None:
        self._call, self._doc = call, doc

    def __call__(self, x):
        return self._call(x)

    @property
    def __doc__(self) -> str:  # type: ignore[override]
        return self._doc() if callable(self._doc) else self._doc


def bind_numpy(fn: Callable, values: tuple, expr: sp.Expr, doc: "str | Callable[[], str]" = "") -> Callable:
    """``fn(x, *params)`` as a numpy callable of x with the parameters fixed (floats);
    ``doc`` a docstring or a function that makes it when it is read."""
    vals = tuple(float(v) for v in values)
    if not expr.has(X):
        const = float(fn(0.0, *vals))
        return _Bound(lambda x, _c=const: np.full(np.shape(x), _c, dtype=float), doc)
    return _Bound(lambda x, _fn=fn, _v=vals: _fn(x, *_v), doc)


def bind_mpmath(fn: Callable, values: tuple, doc: "str | Callable[[], str]" = "") -> Callable:
    """``fn(x, *params)`` as an mpmath callable of x with the parameters fixed to their exact
    values, converted at the working precision of each call (so 0.1 means 1/10 at 90 digits)."""
    cache: dict[int, tuple] = {}

    def bound(x, _fn=fn):
        prec = mpmath.mp.prec
        vals = cache.get(prec)
        if vals is None:
            vals = cache[prec] = tuple(mp_value(v) for v in values)
        return _fn(x, *vals)
    return _Bound(bound, doc)


# ---------------------------------------------------------------------------- form
class Form:
    """The symbolic side of one expression in x and parameters (shared by all values)."""

    def __init__(self, expr: sp.Expr, params: tuple[sp.Symbol, ...]) -> None:
        self.expr = expr
        self.params = params
        self._compiled: dict[tuple, Callable] = {}
        self._lock = threading.Lock()

    @cached_property
    def df(self) -> sp.Expr:
        return classical_diff(self.expr)

    @cached_property
    def df0(self) -> sp.Expr:
        """f'(0)."""
        return self.df.subs(X, 0)

    @cached_property
    def d2f(self) -> sp.Expr:
        return classical_diff(self.df)

    @cached_property
    def odd(self) -> sp.Expr:
        return (self.expr - self.expr.subs(X, -X)) / 2

    @cached_property
    def dodd(self) -> sp.Expr:
        return classical_diff(self.odd)

    @cached_property
    def d2odd(self) -> sp.Expr:
        return classical_diff(self.dodd)

    def derived(self, which: str) -> sp.Expr:
        return self.expr if which == "f" else getattr(self, which)

    def compiled(self, expr: sp.Expr, module: str, extra: tuple = ()) -> Callable:
        """``lambdify((x, *params, *extra), expr, module)``, compiled once per form."""
        key = (expr, module, extra)
        fn = self._compiled.get(key)
        if fn is None:
            fn = sp.lambdify((X, *self.params, *extra), expr, dummify=True,
                             modules=NUMPY_MODULES if module == "numpy" else module)
            with self._lock:
                self._compiled[key] = fn
        return fn

    @lru_cache(maxsize=32)
    def proved_increasing(self, signs: tuple) -> tuple[bool, str]:
        """Whether sympy proves f' > 0 for every x and every parameter of these signs
        (``signs`` as from :func:`signed_symbols`), and a note if the proof was skipped."""
        rep = dict(zip(self.params, signs))
        df = self.df.xreplace(rep)
        if sp.count_ops(df) > 80:
            return False, "proof that f' > 0: skipped (expression too large)"
        from .shape_cache import BOOL, STR, cached_step, tuple_of

        def compute():
            out = bounded(lambda: bool(sp.simplify(df).is_positive), seconds=2.0, what="proof that f' > 0")
            return (bool(out.value), out.note), out.ok
        return cached_step("proof", (df,), compute, tuple_of(BOOL, STR))

    @lru_cache(maxsize=32)
    def antiderivative(self, signs: tuple) -> Bounded:
        """An antiderivative of the expression (parameters of these signs), or a note."""
        rep = dict(zip(self.params, signs))
        e = self.expr.xreplace(rep)

        def integrate():
            anti = sp.integrate(e, X)
            if anti.has(sp.Integral):
                raise ValueError("no closed-form antiderivative")
            return anti
        from .shape_cache import EXPR, STR, cached_step, optional, record

        def compute():
            got = bounded(integrate, what="symbolic energy")
            return got, got.ok or "sympy could not" in got.note
        return cached_step("antiderivative", (e,), compute, record(Bounded, value=optional(EXPR), note=STR))


@lru_cache(maxsize=512)
def form_of(expr: sp.Expr, params: tuple[sp.Symbol, ...]) -> Form:
    """The (cached) :class:`Form` of ``expr`` with these parameter symbols."""
    return Form(expr, params)


def sup_numeric(f_mp: Callable, hi: float) -> float:
    """sup of an increasing f on (0, hi) from values near the end (the fallback of a limit)."""
    with mpmath.workdps(40):
        if math.isfinite(hi):
            pts = [mpmath.mpf(hi) * (1 - mpmath.mpf(10) ** -k) for k in (20, 35)]
        else:
            pts = [mpmath.mpf(10) ** 150, mpmath.mpf(10) ** 300]
        try:
            a, b = (f_mp(p) for p in pts)
        except (ZeroDivisionError, ValueError, OverflowError):
            return math.inf
        if not (mpmath.isfinite(a) and mpmath.isfinite(b)) or abs(b) > 1e300:
            return math.inf
        return float(b) if abs(b - a) <= 1e-15 * abs(b) else math.inf
