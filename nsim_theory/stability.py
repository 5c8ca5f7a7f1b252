"""Where each way of computing F_eff can be trusted: the stability map.

For one law, every method is run over a grid of stresses and compared with a
high-precision reference (:func:`nsim_theory.exact.feff_exact`, 50 digits by default):

* ``auto``                  the evaluator's own route choice (:func:`nsim_theory.numeric.evaluate`);
* ``root (float64)``        its map-by-map Newton route alone (measured kernels);
* ``root (naive float64)``  the same Newton route on the law's plain numpy callables, with
  k_lin - k0 formed by subtraction: the cancellation the evaluator avoids;
* ``series order n``        the weak-regime series truncated to n terms;
* ``closed (stable)``       the evaluator's closed form (tree inversion + expm1/log1p), raw;
* ``closed (sympy.solve)``  :func:`nsim_theory.symbolic.closed_chain`'s closed form, lambdified raw;
* ``mpmath dps=d``          the exact chain at a fixed precision of d digits (no raising).

Each point is classified (:data:`FAILURES`): ok, loses digits (error above ``tol``), did not
converge, overflowed, or left the domain. The library returns data; the faces plot it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Callable, Iterable, Sequence

import numpy as np
import sympy as sp

from . import numeric as N
from .errors import ConvergenceError, DomainError, NsimError
from .exact import feff_exact, feff_fixed_precision
from .laws import Law, X, as_law
from .numeric.closed import SIGMA
from .numeric.codes import EPS
from .numeric.kernels import Kernel, float64_callable
from .numeric.root import root_route
from .numeric.series import eval_tau_series

__all__ = ["FAILURES", "MethodResult", "StabilityMap", "stability_map", "reference", "default_methods",
           "trusted_intervals"]

OK_, LOSES_DIGITS, NO_CONVERGENCE, OVERFLOWS, LEAVES_DOMAIN, UNAVAILABLE = 0, 1, 2, 3, 4, 5
FAILURES: dict[int, str] = {
    OK_: "ok", LOSES_DIGITS: "loses digits", NO_CONVERGENCE: "does not converge",
    OVERFLOWS: "overflows", LEAVES_DOMAIN: "leaves the domain", UNAVAILABLE: "not available",
}


@dataclass(frozen=True)
class MethodResult:
    """One method over the grid: relative error (NaN where it failed) and why it failed."""

    method: str
    rel_error: np.ndarray
    failure: np.ndarray           # FAILURES codes per point
    seconds_per_point: float
    trusted: list[tuple[float, float]]   # maximal sigma intervals with error <= tol
    note: str = ""

    @property
    def max_error(self) -> float:
        e = self.rel_error[np.isfinite(self.rel_error)]
        return float(e.max()) if e.size else math.nan

    def as_dict(self, sigma: np.ndarray) -> dict:
        return {"method": self.method, "max_error": self.max_error, "seconds_per_point": self.seconds_per_point,
                "trusted": self.trusted, "note": self.note,
                "failures": {FAILURES[int(c)]: int(n) for c, n in zip(*np.unique(self.failure, return_counts=True))},
                "points": [{"sigma": float(s), "rel_error": None if not np.isfinite(e) else float(e),
                            "failure": FAILURES[int(f)]} for s, e, f in zip(sigma, self.rel_error, self.failure)]}


@dataclass(frozen=True)
class StabilityMap:
    """Every method's error against the reference, for one law."""

    law_name: str
    sigma: np.ndarray
    reference: np.ndarray         # F_eff at reference_digits (NaN where F_eff does not exist)
    reference_digits: int
    tol: float
    methods: dict[str, MethodResult] = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"law": self.law_name, "tol": self.tol, "reference_digits": self.reference_digits,
                "sigma_range": [float(self.sigma.min()), float(self.sigma.max())],
                "methods": {k: v.as_dict(self.sigma) for k, v in self.methods.items()}}


def trusted_intervals(sigma: np.ndarray, ok: np.ndarray) -> list[tuple[float, float]]:
    """Maximal runs of consecutive grid points where ``ok`` holds, as (first, last) sigma."""
    out, start = [], None
    for i, good in enumerate(ok):
        if good and start is None:
            start = i
        if not good and start is not None:
            out.append((float(sigma[start]), float(sigma[i - 1])))
            start = None
    if start is not None:
        out.append((float(sigma[start]), float(sigma[-1])))
    return out


@lru_cache(maxsize=32)
def _reference_cached(key, law: Law, sigma: tuple, digits: int) -> tuple:
    out = []
    for s in sigma:
        try:
            out.append(float(feff_exact(law, s, digits).feff))
        except NsimError:
            out.append(math.nan)
    return tuple(out)


def reference(law: Law | str, sigma: Sequence[float], digits: int = 50) -> np.ndarray:
    """F_eff at ``digits`` significant digits (NaN where it does not exist), cached."""
    law = as_law(law)
    return np.array(_reference_cached(law.numeric_view.key, law, tuple(float(s) for s in sigma), digits))


# ---------------------------------------------------------------------------- methods
Method = Callable[[Law, np.ndarray], tuple[np.ndarray, np.ndarray]]   # -> (feff, failure codes)


def _failure_codes(st: np.ndarray) -> np.ndarray:
    """The evaluator's per-point status as this chart's failure code: every status but these
    three leaves F_eff's domain (LOW_ACCURACY is a value, judged against mpmath like any other)."""
    fail = np.full(st.shape, LEAVES_DOMAIN, np.int8)
    fail[(st == N.OK) | (st == N.LOW_ACCURACY)] = OK_
    fail[st == N.NOT_CONVERGED] = NO_CONVERGENCE
    fail[st == N.OVERFLOW] = OVERFLOWS
    return fail


def _from_status(res: N.FeffArrays) -> tuple[np.ndarray, np.ndarray]:
    fail = _failure_codes(res.status)
    return np.where(fail == 0, res.feff, np.nan), fail


def _evaluator(method: str) -> Method:
    def run(law: Law, s: np.ndarray):
        return _from_status(N.evaluate(law, s, errors="flag", method=method))
    return run


def _series(order: int) -> Method:
    """The weak-regime series with its first ``order`` nonzero terms."""
    def run(law: Law, s: np.ndarray):
        ws = N.prepare(law).series
        if ws is None:
            raise NsimError("no weak-regime series")
        c = ws.feff.copy()
        nz = np.flatnonzero(c)
        c[nz[order:]] = 0.0
        with np.errstate(all="ignore"):
            f = eval_tau_series(c, ws.p, s)
        fail = np.where(np.isfinite(f), OK_, OVERFLOWS).astype(np.int8)
        return np.where(fail == 0, f, np.nan), fail
    return run


def _naive_root(law: Law, s: np.ndarray):
    """The Newton route on law.np callables: f' - k0 and f~' - k0 formed by subtraction."""
    plan = N.prepare(law)
    k0 = plan.k0
    raw = {
        "f": law.np.f, "d2f": law.np.d2f, "odd": law.np.odd, "d2odd": law.np.d2odd,
        "D": lambda x: law.np.df(x) - k0, "G": lambda x: law.np.dodd(x) - k0,
    }
    kernels = {k: Kernel(k, fn, None, 0.0, EPS) for k, fn in raw.items()}
    naive = replace(plan, k=kernels, sigma_edge=math.inf, dk_edge=math.inf, lazy_series=None,
                    series_bound=0.0, closed=None)
    naive.gamma_table, naive.x_table = plan.gamma_table, plan.x_table
    with np.errstate(all="ignore"):
        f_, k_, x_, st, _, _ = root_route(naive, s, False)
    fail = _failure_codes(st)
    fail[(st == N.OK) & ~np.isfinite(f_)] = OVERFLOWS
    return np.where(fail == 0, f_, np.nan), fail


def _closed_symbolic(law: Law, s: np.ndarray):
    from . import symbolic
    chain = getattr(symbolic, "closed_chain", None)
    cf = chain(law, seconds=8.0).feff if chain is not None else symbolic.closed_form(law, seconds=8.0)
    if cf is None:
        raise NsimError("sympy.solve found no closed form")
    fn = float64_callable(sp.sympify(cf).subs(SIGMA, X))
    with np.errstate(all="ignore"):
        f = np.real_if_close(np.asarray(fn(s.astype(float)), dtype=complex if np.iscomplexobj(fn(s[:1])) else float))
    f = np.asarray(f, dtype=float) if not np.iscomplexobj(f) else np.full(s.shape, np.nan)
    fail = np.where(np.isfinite(f), OK_, OVERFLOWS).astype(np.int8)
    return np.where(fail == 0, f, np.nan), fail


def _mpmath(dps: int) -> Method:
    def run(law: Law, s: np.ndarray):
        out = np.full(s.shape, np.nan)
        fail = np.zeros(s.shape, np.int8)
        for i, v in enumerate(s):
            try:
                out[i] = float(feff_fixed_precision(law, float(v), dps).feff)
            except DomainError:
                fail[i] = LEAVES_DOMAIN
            except ConvergenceError:
                fail[i] = NO_CONVERGENCE
            except (ZeroDivisionError, ValueError, OverflowError):
                fail[i] = LEAVES_DOMAIN
        return out, fail
    return run


def default_methods(series_orders: Iterable[int] = (1, 2, 4, 8), mp_dps: Iterable[int] = (15, 30)
                    ) -> dict[str, Method]:
    """The methods of the map, by name (float64 ones first)."""
    m: dict[str, Method] = {"auto": _evaluator("auto"), "root (float64)": _evaluator("root"),
                            "root (naive float64)": _naive_root}
    for n in series_orders:
        m[f"series order {n}"] = _series(n)
    m["closed (stable)"] = _evaluator("closed")
    m["closed (sympy.solve)"] = _closed_symbolic
    for d in mp_dps:
        m[f"mpmath dps={d}"] = _mpmath(d)
    return m


def stability_map(law: Law | str, *, sigma: Sequence[float] | None = None,
                  methods: dict[str, Method] | None = None, reference_digits: int = 50,
                  tol: float = 1e-12, timing_points: int = 20000,
                  progress: Callable[[str], None] | None = None) -> StabilityMap:
    """Relative error of every method against ``reference_digits``-digit mpmath over ``sigma``.

    ``sigma`` defaults to 61 points from 1e-12 to 1e8 (inside the law's range). Float
    methods are timed on ``timing_points`` stresses drawn over the same range, mpmath
    ones on the grid itself. ``progress`` is called with each method's name.
    """
    law = as_law(law)
    s = np.logspace(-12, 8, 61) if sigma is None else np.asarray(sigma, dtype=float)
    if math.isfinite(law.sigma_max):
        s = s[s < law.sigma_max]
    ref = reference(law, s, reference_digits)
    methods = default_methods() if methods is None else methods
    rng = np.random.default_rng(0)
    timing = 10 ** rng.uniform(np.log10(s.min()), np.log10(s.max()), timing_points)
    results: dict[str, MethodResult] = {}
    for name, fn in methods.items():
        if progress is not None:
            progress(name)
        try:
            f, fail = fn(law, s)
        except NsimError as exc:
            results[name] = MethodResult(name, np.full(s.shape, np.nan), np.full(s.shape, UNAVAILABLE, np.int8),
                                         math.nan, [], str(exc))
            continue
        if name.startswith("mpmath"):
            t0 = time.perf_counter()
            fn(law, s[:: max(1, s.size // 8)])
            per = (time.perf_counter() - t0) / len(s[:: max(1, s.size // 8)])
        else:
            fn(law, timing[:100])
            reps = []
            for _ in range(3):
                t0 = time.perf_counter()
                fn(law, timing)
                reps.append(time.perf_counter() - t0)
            per = float(np.median(reps)) / timing.size
        with np.errstate(all="ignore"):
            err = np.abs(f - ref) / np.abs(ref)
        fail = fail.copy()
        fail[(fail == OK_) & ~np.isfinite(ref)] = LEAVES_DOMAIN
        fail[(fail == OK_) & ~(err <= tol)] = LOSES_DIGITS
        err = np.where(np.isfinite(f) & np.isfinite(ref), err, np.nan)
        results[name] = MethodResult(name, err, fail, per, trusted_intervals(s, fail == OK_))
    return StabilityMap(law.name, s, ref, reference_digits, tol, results)
