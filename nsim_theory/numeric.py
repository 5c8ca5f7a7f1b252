"""Fast F_eff over numpy arrays: the vectorised float64 evaluator of the NSIM chain.

    sigma --f^-1--> gamma --f'--> k_lin ~ k_nl --(f~')^-1--> x_eff --f~--> F_eff   (SI Eq. 16)

One entry point, :func:`evaluate`, returns a :class:`FeffArrays` with F_eff, k_lin,
x_eff, a per-point ``status`` (0 = ok, see :data:`STATUS_MESSAGES`) and the ``route``
that produced each point (:data:`ROUTE_NAMES`):

* ``series``  the weak-regime Puiseux series, where sigma is inside its measured radius;
* ``closed``  a closed form of the whole chain, only on the stress interval where it was
  checked against 50-digit mpmath when the law was prepared;
* ``root``    map by map, the inversions f^-1 and (f~')^-1 by a vectorised safeguarded
  Newton method started from a log-log interpolation table;
* ``edge``    the same in the distance to a finite end of the domain (y = x_max - x),
  where x itself can no longer be resolved (the worm-like chain at large stress);
* ``extended`` the root route redone in extended-range long double for the points
  where float64 overflows (exp(50 x) at sigma ~ 1e306).

Cancellation is removed where it arises, not hidden: k_lin - k0 and k_nl - k0 are never
formed by subtraction; each kernel (f, f' - k0, f~' - k0, f~, and their edge forms) is
chosen among algebraically equal forms (as written, expm1/log1p-rewritten, cancelled,
Horner) and blended with its Taylor polynomial below a switch point, each choice made by
measuring it against mpmath when the law is prepared (once, cached per law).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Callable

import mpmath
import numpy as np
import sympy as sp
from sympy.codegen.cfunctions import log1p as _sp_log1p
from sympy.codegen.rewriting import optimize, optims_c99

from .errors import ConvergenceError, DomainError, LawError, NotInvertibleError, NsimError
from .domain import NUMPY_MODULES, classical_diff, one_sided
from .existence import knl_profile
from .forms import abstract_numbers, bind_mpmath, bounded, mp_value
from .laws import Law, X, as_law
from .shape_cache import cached_step

__all__ = [
    "evaluate", "FeffArrays", "prepare", "Plan",
    "STATUS_MESSAGES", "ROUTE_NAMES", "OK", "NEGATIVE", "BEYOND_RANGE", "SOFTENED", "BEYOND_KNL",
    "NOT_INVERTIBLE", "NOT_CONVERGED", "NOT_A_NUMBER", "OVERFLOW", "LOW_ACCURACY",
    "ZERO", "SERIES", "CLOSED", "ROOT", "EDGE", "EXTENDED", "NONE", "TARGET_RTOL", "METHODS",
]

EPS = float(np.finfo(float).eps)
TARGET_RTOL = 1e-12          # the accuracy the auto route promises (flagged LOW_ACCURACY above)
_WIDE = np.longdouble        # condition numbers of the error estimate (range, not digits)
_KERNEL_SAFETY = 8.0         # measured kernel error (max over the grid) times this enters the estimate
_CLOSED_MATCH = 64 * EPS     # a closed form must match the root route this well where it is used
_CHUNK = 16384               # points per block (keeps the working set in cache)

# ---------------------------------------------------------------------------- codes
OK, NEGATIVE, BEYOND_RANGE, SOFTENED, BEYOND_KNL = 0, 1, 2, 3, 4
NOT_INVERTIBLE, NOT_CONVERGED, NOT_A_NUMBER, OVERFLOW, LOW_ACCURACY = 5, 6, 7, 8, 9

STATUS_MESSAGES: dict[int, str] = {
    OK: "ok",
    NEGATIVE: "sigma < 0: NSIM infers tensile stress only",
    BEYOND_RANGE: "sigma at or beyond sup f: no prestrain gives this stress",
    SOFTENED: "k_lin <= k0: the spring softens (or stays linear) under this stress, so no probe "
              "force reproduces its stiffness and NSIM has no answer",
    BEYOND_KNL: "k_lin beyond sup f~': no probe displacement reaches this stiffness",
    NOT_INVERTIBLE: "the odd part of f is linear: k_nl is constant and F_eff does not exist",
    NOT_CONVERGED: "an inversion did not converge",
    NOT_A_NUMBER: "sigma is NaN",
    OVERFLOW: "the result is beyond the float64 range even in extended precision",
    LOW_ACCURACY: "value returned, but its estimated relative error exceeds TARGET_RTOL "
                  "(use nsim_theory.exact.feff_exact for this point)",
}
_STATUS_ERROR: dict[int, type[NsimError]] = {
    NEGATIVE: DomainError, BEYOND_RANGE: DomainError, SOFTENED: DomainError, BEYOND_KNL: DomainError,
    NOT_INVERTIBLE: NotInvertibleError, NOT_CONVERGED: ConvergenceError, NOT_A_NUMBER: DomainError,
    OVERFLOW: DomainError,
}

NONE, ZERO, SERIES, CLOSED, ROOT, EDGE, EXTENDED = -1, 0, 1, 2, 3, 4, 5
ROUTE_NAMES: dict[int, str] = {
    NONE: "none (invalid point)", ZERO: "sigma = 0 (exact)", SERIES: "weak-regime series",
    CLOSED: "closed form", ROOT: "root finding", EDGE: "root finding near the domain edge",
    EXTENDED: "root finding in extended range (long double)",
}
METHODS = ("auto", "series", "closed", "root")
SIGMA = sp.Symbol("sigma", positive=True)   # the same symbol as nsim_theory.symbolic.SIGMA


# ---------------------------------------------------------------------------- result
@dataclass(frozen=True, repr=False)
class FeffArrays:
    """F_eff(sigma) over an array, with how each point was obtained.

    ``status`` holds :data:`STATUS_MESSAGES` codes (0 = ok; ``LOW_ACCURACY`` keeps its
    value), ``route`` :data:`ROUTE_NAMES` codes. Values of invalid points are NaN and
    always carry a nonzero status. ``error_estimate`` is the estimated relative error
    of ``feff`` (None unless asked for). ``notes`` names the symbolic steps that were
    skipped (time limit, sympy failure) and the numeric fallback taken.
    """

    sigma: np.ndarray
    feff: np.ndarray
    k_lin: np.ndarray
    x_eff: np.ndarray
    status: np.ndarray
    route: np.ndarray
    error_estimate: np.ndarray | None
    law_name: str = ""
    method: str = "auto"
    notes: tuple[str, ...] = ()     # symbolic steps of the preparation that were skipped, and the fallback
    ratio_at_zero: float = math.inf     # lim F_eff/sigma at sigma -> 0 (1 for an odd law)

    @property
    def ok(self) -> np.ndarray:
        """Points with status 0."""
        return self.status == OK

    @property
    def usable(self) -> np.ndarray:
        """Points with a value (ok or LOW_ACCURACY)."""
        return (self.status == OK) | (self.status == LOW_ACCURACY)

    @property
    def success(self) -> bool:
        return bool(np.all(self.ok))

    @property
    def ratio(self) -> np.ndarray:
        """F_eff / sigma (the NSIM ratio; at sigma = 0 its limit, +inf where F_eff ~ sqrt(sigma))."""
        with np.errstate(divide="ignore", invalid="ignore"):
            r = self.feff / self.sigma
        return np.where((self.sigma == 0) & self.usable, self.ratio_at_zero, r)

    @property
    def message(self) -> str:
        codes, counts = np.unique(self.status, return_counts=True)
        if codes.size == 0:
            return "no points"
        parts = [f"{n} {STATUS_MESSAGES[int(c)]}" if c else f"{n} ok" for c, n in zip(codes, counts)]
        routes, rcounts = np.unique(self.route[self.usable], return_counts=True)
        via = ", ".join(f"{n} by {ROUTE_NAMES[int(r)]}" for r, n in zip(routes, rcounts))
        return "; ".join(parts) + (f" ({via})" if via else "")

    def __repr__(self) -> str:
        return (f"FeffArrays(law={self.law_name!r}, n={self.sigma.size}, success={self.success}, "
                f"message={self.message!r})")


# ---------------------------------------------------------------------------- series algebra (mpmath)
def _smul(a: list, b: list, n: int) -> list:
    la, lb = min(len(a), n), min(len(b), n)
    zero = mpmath.mpf(0)
    return [mpmath.fdot(a[max(0, k - lb + 1):min(k, la - 1) + 1],
                        b[k - max(0, k - lb + 1):k - min(k, la - 1) - 1 if k - min(k, la - 1) - 1 >= 0 else None:-1])
            if k < la + lb - 1 else zero for k in range(n)]


def _scompose(a: list, b: list, n: int) -> list:
    """a(b(t)) truncated to n coefficients; b[0] must be 0."""
    out = [mpmath.mpf(0)] * n
    for c in reversed(a[:n]):
        out = _smul(out, b, n)
        out[0] += c
    return out


def _srecip(a: list, n: int) -> list:
    """1 / a(t) with a[0] != 0."""
    r = [mpmath.mpf(0)] * n
    r[0] = 1 / a[0]
    for k in range(1, n):
        r[k] = -mpmath.fdot(a[1:min(k, len(a) - 1) + 1], r[k - 1::-1][:min(k, len(a) - 1)]) / a[0]
    return r


def _srevert(a: list, n: int) -> list:
    """Compositional inverse of a (a[0] = 0, a[1] != 0), n coefficients (Lagrange inversion)."""
    q = _srecip(a[1:n + 1], n)            # t / a(t)
    b = [mpmath.mpf(0)] * n
    qn = [mpmath.mpf(1)] + [mpmath.mpf(0)] * (n - 1)
    for k in range(1, n):
        qn = _smul(qn, q, n)
        b[k] = qn[k - 1] / k
    return b


def _spow(u: list, alpha, n: int) -> list:
    """u(t)^alpha with u[0] = 1 (J.C.P. Miller recurrence)."""
    y = [mpmath.mpf(0)] * n
    y[0] = mpmath.mpf(1)
    for k in range(1, n):
        s = mpmath.mpf(0)
        for j in range(1, min(k, len(u) - 1) + 1):
            s += ((alpha + 1) * j - k) * u[j] * y[k - j]
        y[k] = s / k
    return y


def _lead(c: list, start: int = 0, scale=1) -> int | None:
    tiny = mpmath.mpf(10) ** (-mpmath.mp.dps + 8) * scale
    for i in range(start, len(c)):
        if abs(c[i]) > tiny:
            return i
    return None


@dataclass(frozen=True)
class WeakSeries:
    """F_eff, x_eff in powers of tau = sigma^(1/p); k_lin - k0 in powers of sigma."""

    p: int
    feff: np.ndarray        # coefficients of tau^j, j = 0..M-1
    x_eff: np.ndarray
    dk: np.ndarray          # coefficients of sigma^j
    radius: float           # sigma below which the truncation error is below eps
    leading_power: float    # F_eff ~ c sigma^leading_power
    leading_coefficient: float

    def terms(self, order: int | None = None) -> np.ndarray:
        """Coefficients truncated to tau^order."""
        c = self.feff.copy()
        if order is not None:
            c[order + 1:] = 0
        return c


def _weak_series(aR: list, aL: list, k0, M: int) -> WeakSeries | None:
    """Puiseux series of the chain from the Taylor coefficients of the two branches."""
    n = len(aR)
    o = [(aR[i] - (-1) ** i * aL[i]) / 2 for i in range(n)]           # f~ on x > 0
    g = [mpmath.mpf(0)] + [(i + 1) * o[i + 1] for i in range(1, n - 1)]  # f~' - k0
    d = [mpmath.mpf(0)] + [(i + 1) * aR[i + 1] for i in range(1, n - 1)]  # f' - k0
    p = _lead(g, 1, k0)
    if p is None or g[p] <= 0:
        return None
    ell0 = _lead(d, 1, k0)      # f' - k0 ~ x^ell0: k_lin - k0 starts at sigma^ell0
    if ell0 is None:
        return None
    ns = ell0 + M // p + 2
    if len(aR) < ns + 1:
        return None
    gam = _srevert(aR[:ns + 1], ns + 1)
    dk = _scompose(d, gam, ns + 1)
    ell = _lead(dk, 1, k0)
    if ell is None or dk[ell] <= 0:
        return None
    # Delta k(tau) = dk[ell] tau^(p ell) (1 + r(tau));  w = (Delta k / g_p)^(1/p)
    r = [mpmath.mpf(0)] * M
    for j in range(ell, ns + 1):
        if (j - ell) * p < M:
            r[(j - ell) * p] = dk[j] / dk[ell]
    w = [mpmath.mpf(0)] * M
    wpow = _spow(r, mpmath.mpf(1) / p, M)
    lead = (dk[ell] / g[p]) ** (mpmath.mpf(1) / p)
    for j in range(M - ell):
        w[j + ell] = lead * wpow[j]
    # G(x) = g_p x^p (1 + h(x)), phi(x) = x (1 + h)^(1/p), x = phi^-1(w)
    h = [g[p + j] / g[p] if p + j < len(g) else mpmath.mpf(0) for j in range(M)]
    h[0] = mpmath.mpf(1)
    hp = _spow(h, mpmath.mpf(1) / p, M)
    phi = [mpmath.mpf(0)] + hp[:M - 1]
    x = _scompose(_srevert(phi, M), w, M)
    F = _scompose(o[:M], x, M)
    j0 = _lead(F, 1, k0)
    if j0 is None:
        return None
    radius = min(_radius(F, p), _radius(x, p), _radius(dk[:min(ns + 1, M)], 1))
    dk_sigma = [float(dk[j]) for j in range(min(ns + 1, M))]
    return WeakSeries(p, np.array([float(c) for c in F]), np.array([float(c) for c in x]),
                      np.array(dk_sigma), radius, j0 / p, float(F[j0]))


def _leading_ratio(aR: list, aL: list, k0, M: int) -> float | None:
    """lim F_eff/sigma at sigma -> 0 (as :func:`_ratio_at_zero` of :func:`_weak_series`) from
    the leading Taylor terms alone, without the series algebra: F_eff ~ k0 x_eff with
    g_p x_eff^p ~ d_l (sigma/k0)^l. None where only the series can tell (rounding noise
    below the leading term of f' - k0)."""
    with mpmath.workdps(40):
        n = len(aR)
        o1 = (aR[1] + aL[1]) / 2
        g = [mpmath.mpf(0)] + [(i + 1) * (aR[i + 1] - (-1) ** (i + 1) * aL[i + 1]) / 2 for i in range(1, n - 1)]
        d = [mpmath.mpf(0)] + [(i + 1) * aR[i + 1] for i in range(1, n - 1)]
        p = _lead(g, 1, k0)
        ell = _lead(d, 1, k0)
        if p is None or g[p] <= 0 or ell is None or len(aR) < ell + M // p + 3:
            return math.inf                   # _weak_series gives no series: no finite limit
        if any(d[j] != 0 for j in range(1, ell)):
            return None
        if d[ell] <= 0:
            return math.inf
        if ell != p:
            return 0.0 if ell > p else math.inf
        return float(o1 * (d[ell] / aR[1] ** ell / g[p]) ** (mpmath.mpf(1) / p))


def _f64_mul(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    return np.convolve(a[:n], b[:n])[:n]


def _f64_revert(a: np.ndarray, n: int) -> np.ndarray:
    """:func:`_srevert` in float64: [s^k] a^-1 = [t^(k-1)] (t / a(t))^k / k (Lagrange)."""
    head = np.zeros(n + 1)
    head[:min(a.size - 1, n + 1)] = a[1:n + 2]
    q = np.zeros(n)
    q[0] = 1 / head[0]
    for k in range(1, n):
        q[k] = -np.dot(head[1:k + 1], q[k - 1::-1][:k]) / head[0]
    b, qn = np.zeros(n), np.eye(1, n)[0]
    for k in range(1, n):
        qn = _f64_mul(qn, q, n)
        b[k] = qn[k - 1] / k
    return b


def _f64_compose(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros(n)
    for c in a[:n][::-1]:
        out = _f64_mul(out, b, n)
        out[0] += c
    return out


def _f64_pow(u: np.ndarray, alpha: float, n: int) -> np.ndarray:
    y = np.zeros(n)
    y[0] = 1.0
    for k in range(1, n):
        j = np.arange(1, min(k, u.size - 1) + 1)
        y[k] = np.sum(((alpha + 1) * j - k) * u[j] * y[k - j]) / k
    return y


def _f64_radius(c: np.ndarray, p: int, noise: float = 1e-13) -> float:
    """:func:`_radius` of float64 coefficients (below ``noise`` of the leading one: rounding)."""
    nz = np.flatnonzero(c[1:]) + 1
    if nz.size == 0:
        return math.inf
    j0 = int(nz[0])
    tail = [j for j in range(j0 + 1, c.size) if abs(c[j]) > noise * abs(c[j0])]
    tau = min((EPS / 4 * abs(c[j0] / c[j])) ** (1.0 / (j - j0)) for j in tail[-2:]) if tail else math.inf
    return tau ** p if math.isfinite(tau) else math.inf


def _series_bound(aR: list, aL: list, k0: float, M: int) -> float:
    """An upper bound (with a factor 4 to spare) of the weak series' radius, in float64.

    The series of :func:`_weak_series` done in float64 numpy (a millisecond, not the 40-digit
    series algebra), so the series is built only when a stress below this bound is asked
    for; never above 4 times the radius of the k_lin - k0 series alone. inf where the
    float64 series cannot tell (then the series is built whenever it may serve).
    """
    a = np.array([float(c) for c in aR])
    o = np.array([float((aR[i] - (-1) ** i * aL[i]) / 2) for i in range(len(aR))])
    g = np.concatenate([[0.0], np.arange(2, len(o)) * o[2:]])     # f~' - k0
    d = np.concatenate([[0.0], np.arange(2, len(a)) * a[2:]])     # f' - k0
    tiny = 1e-10 * abs(k0)

    def lead(c):
        return next((i for i in range(1, c.size) if abs(c[i]) > tiny), None)
    p = lead(g)
    if p is None or g[p] <= 0 or a[1] == 0:
        return math.inf
    n = M // p + 3
    gam = _f64_revert(a, n)           # gamma(sigma) = f^-1
    dk = _f64_compose(d, gam, n)
    if not np.all(np.isfinite(dk)):
        return math.inf
    bound = 4 * _radius(list(dk), 1)
    # the whole chain, as _weak_series: dk -> w = (dk / g_p)^(1/p) -> x_eff -> F_eff
    ell0 = lead(d)
    if ell0 is None:
        return bound
    n = ell0 + M // p + 3
    dk = _f64_compose(d, _f64_revert(a, n), n)
    ell = lead(dk)
    if ell is None or dk[ell] <= 0:
        return bound
    r = np.zeros(M)
    for j in range(ell, n):
        if (j - ell) * p < M:
            r[(j - ell) * p] = dk[j] / dk[ell]
    w = np.zeros(M)
    w[ell:] = (dk[ell] / g[p]) ** (1.0 / p) * _f64_pow(r, 1.0 / p, M)[:M - ell]
    h = np.array([g[p + j] / g[p] if p + j < g.size else 0.0 for j in range(M)])
    h[0] = 1.0
    phi = np.concatenate([[0.0], _f64_pow(h, 1.0 / p, M)[:M - 1]])
    x = _f64_compose(_f64_revert(phi, M), w, M)
    F = _f64_compose(o[:M], x, M)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(F))):
        return bound
    return min(bound, 4 * min(_f64_radius(F, p), _f64_radius(x, p), _f64_radius(dk[:M], 1)))


def _radius(c: list, p: int) -> float:
    """sigma below which the last two retained terms are below eps of the leading one.

    Coefficients below 1e-28 of the leading one are rounding noise of an exact
    cancellation (the series terminates), not terms.
    """
    j0 = _lead(c, 1)
    if j0 is None:
        return math.inf
    nz = [j for j in range(j0 + 1, len(c)) if abs(c[j]) > abs(c[j0]) * mpmath.mpf(10) ** -28]
    tau = mpmath.inf
    for j in nz[-2:]:
        tau = min(tau, (mpmath.mpf(EPS) / 4 * abs(c[j0] / c[j])) ** (mpmath.mpf(1) / (j - j0)))
    return float(tau ** p) if mpmath.isfinite(tau) else math.inf


def _horner(c: np.ndarray, t: np.ndarray) -> np.ndarray:
    out = np.full_like(t, c[-1])
    for ci in c[-2::-1]:
        out *= t
        out += ci
    return out


def _eval_tau_series(c: np.ndarray, p: int, sigma: np.ndarray) -> np.ndarray:
    """sum_j c_j sigma^(j/p), using Horner in sigma when only one residue class occurs."""
    nz = np.flatnonzero(c)
    if nz.size == 0:
        return np.zeros_like(sigma)
    j0 = int(nz[0])
    if np.all((nz - j0) % p == 0):
        sub = c[j0::p]
        base = _horner(sub, sigma)
        if j0 == 0:
            return base
        return base * (np.sqrt(sigma) if 2 * j0 == p else sigma ** (j0 / p))
    tau = np.sqrt(sigma) if p == 2 else sigma ** (1.0 / p)
    return _horner(c, tau)


# ---------------------------------------------------------------------------- kernels
@dataclass
class _Kernel:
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
    measure: Callable[["_Kernel"], float] | None = None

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
            out[small] = _horner(self.taylor, x[small])
        return out


def _lambdify(expr: sp.Expr, params: tuple = ()) -> Callable:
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


def _bind(fn: Callable, values: tuple) -> Callable:
    """fn(x, *params) with the parameters fixed."""
    if not values:
        return fn
    return lambda x, _fn=fn, _v=values: _fn(x, *_v)


def _candidates(expr: sp.Expr) -> tuple[list[sp.Expr], list[str]]:
    """:func:`_rewrites` of expr, kept on disk between processes (:mod:`nsim_theory.shape_cache`)."""
    def compute():
        forms, notes = _rewrites(expr)
        return (forms, notes), not notes
    return cached_step("rewrites", (expr,), compute)


def _rewrites(expr: sp.Expr) -> tuple[list[sp.Expr], list[str]]:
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


def _score(e: np.ndarray) -> tuple[int, float]:
    fin = e[np.isfinite(e)]
    return (int(e.size - fin.size), float(np.max(fin, initial=0.0)))


def _overflows(fn: Callable, grid: np.ndarray) -> np.ndarray:
    """Grid points where a float64 callable overflows (inf, or NaN after a value above 1e250)."""
    with np.errstate(all="ignore"):
        try:
            v = np.abs(np.asarray(fn(grid.copy()), dtype=float)) * np.ones(grid.shape)
        except Exception:   # a form numpy cannot evaluate decides nothing
            return np.zeros(grid.shape, bool)
    big = np.maximum.accumulate(np.where(np.isfinite(v), v, 0.0)) > 1e250
    return np.isinf(v) | (np.isnan(v) & np.concatenate([[False], big[:-1]]))


def _reference(mp_fn: Callable, grid: np.ndarray, skip: np.ndarray | None = None) -> np.ndarray:
    """mp_fn on the grid at 90 digits (the kernels' own cancellation must not reach it); NaN
    where it cannot be evaluated, and at ``skip`` (where float64 overflows, so would the
    reference's cost: sinh(exp(x**2)) at x = 1e3 asks mpmath for a 10^434294 exponent)."""
    ref = []
    skip = np.zeros(grid.shape, bool) if skip is None else skip
    with mpmath.workdps(90):
        for x, sk in zip(grid, skip):
            if sk:
                ref.append(math.nan)
                continue
            try:
                v = mp_fn(mpmath.mpf(float(x)))
                ref.append(float(v) if isinstance(v, mpmath.mpf) and mpmath.isfinite(v) else math.nan)
            except (ZeroDivisionError, ValueError, OverflowError, TypeError):
                ref.append(math.nan)
    return np.array(ref)


def _rel_error(vals: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """|vals - ref| / |ref| where ref is a usable number (0 elsewhere), inf where vals is not finite."""
    good = np.isfinite(ref) & (ref != 0)
    e = np.full(ref.shape, np.inf)
    with np.errstate(all="ignore"):
        e[good] = np.abs(vals[good] - ref[good]) / np.abs(ref[good])
    e[~good] = 0.0
    return np.where(np.isfinite(e), e, np.inf)


def _taylor_switch(direct: Callable, taylor: list, grid: np.ndarray) -> tuple[np.ndarray | None, float]:
    """Where the Taylor polynomial should replace the direct form: measured against the
    polynomial itself (40-digit coefficients, evaluated in long double) where its truncation
    is negligible, with its own truncation and rounding errors modelled from its terms. No
    mpmath: this is the part of a kernel's calibration every law pays.
    """
    tc = np.array([float(c) for c in taylor])
    tl = np.array([np.longdouble(mpmath.nstr(c, 24)) for c in taylor])
    nz = [j for j, c in enumerate(taylor) if c != 0]
    if not nz:
        return None, 0.0
    xl = grid.astype(np.longdouble)
    with np.errstate(all="ignore"):
        P = _horner(tl, xl.copy())
        absP = _horner(np.abs(tl), xl.copy())
        if nz[-1] < len(taylor) - 3:    # exact zeros at the end: a polynomial, nothing truncated
            trunc = np.zeros_like(xl)
        else:                           # the tail is about the size of the last two terms kept
            trunc = sum(np.abs(tl[j]) * xl ** j for j in nz[-2:]) / np.abs(P)
        e_tay = (trunc + 2 * EPS * absP / np.abs(P)).astype(float)
        known = np.isfinite(e_tay) & (trunc < 1e-18) & (P != 0)
        d = direct(grid.copy())
        e_dir = np.where(known, np.abs((d - P) / P).astype(float), 0.0)
        e_dir = np.where(np.isfinite(d) | ~known, e_dir, 1.0)
    e_tay = np.where(np.isfinite(e_tay), e_tay, 1.0)
    # split index i: Taylor on grid[:i], direct on grid[i:]; minimise the worst error, then the sum
    n = grid.size
    head = np.concatenate([[0.0], np.maximum.accumulate(e_tay)])
    tail = np.concatenate([np.maximum.accumulate(e_dir[::-1])[::-1], [0.0]])
    csum = np.concatenate([[0.0], np.cumsum(e_tay)]) + np.concatenate([np.cumsum(e_dir[::-1])[::-1], [0.0]])
    worst = np.maximum(head, tail)
    i = int(np.lexsort((csum, worst))[0])
    if i > 0 and worst[i] < 0.5 * tail[0]:
        return tc, float(grid[i - 1]) if i == n else float(np.sqrt(grid[i - 1] * grid[i]))
    return None, 0.0


def _calibrate(name: str, kf: "_KernelForms", floats: tuple, exact: tuple, taylor: list | None,
               grid: np.ndarray) -> _Kernel:
    """One kernel of a law: its float64 form, chosen once per law shape (the first law of the
    family measures every candidate against 90-digit mpmath), and its Taylor switch point,
    chosen per law without mpmath (:func:`_taylor_switch`). Its error is measured against
    mpmath when first needed (error estimates)."""
    mp_fn = bind_mpmath(kf.mp, exact)
    cands = [(src, _bind(fn, floats)) for src, fn in kf.candidates]
    ref_box: dict[str, np.ndarray] = {}

    def ref() -> np.ndarray:
        if "ref" not in ref_box:
            ref_box["ref"] = _reference(mp_fn, grid, _overflows(cands[0][1], grid) if cands else None)
        return ref_box["ref"]

    with kf.lock:
        if kf.best is None:
            scores = []
            for _, fn in cands:
                try:
                    scores.append(_score(_rel_error(np.asarray(fn(grid.copy()), dtype=float), ref())))
                except Exception:  # a form numpy cannot evaluate is not a candidate
                    scores.append((grid.size + 1, math.inf))
            kf.best = int(min(range(len(scores)), key=scores.__getitem__)) if scores else -1
    if kf.best < 0:
        raise LawError(f"the kernel {name} = {kf.expr} cannot be evaluated in float64")
    source, direct = cands[kf.best]
    tc, switch = _taylor_switch(direct, taylor, grid) if taylor is not None else (None, 0.0)

    def measure(kernel: _Kernel) -> tuple[float, np.ndarray]:
        e = _rel_error(np.asarray(kernel(grid.copy()), dtype=float), ref())
        # the grid samples the error; between its points a kernel with cancellation can do a few
        # times worse, so the estimate carries a safety factor (inf where it was not finite)
        local = np.maximum(_KERNEL_SAFETY * e, EPS)
        finite = local[np.isfinite(local)]
        return (float(np.max(finite)) if finite.size else math.inf), local
    return _Kernel(name, direct, tc, switch, None, source, measure, grid)


# ---------------------------------------------------------------------------- plan
@dataclass
class _Table:
    """ln(target) -> ln(unknown) on a uniform grid, for Newton's starting points."""

    u0: float
    h: float
    v: np.ndarray
    s: np.ndarray
    lo_slope: float
    hi_slope: float
    outer: "_Table | None" = None

    def __call__(self, lt: np.ndarray) -> np.ndarray:
        t = (lt - self.u0) / self.h
        n = self.v.size
        i = np.clip(t, 0, n - 2).astype(np.intp)
        frac = t - i
        out = np.take(self.v, i) + frac * np.take(self.s, i)
        below = t < 0
        if np.any(below):
            out[below] = (self.outer(lt[below]) if self.outer is not None
                          else self.v[0] + (lt[below] - self.u0) * self.lo_slope)
        above = t > n - 1
        if np.any(above):
            out[above] = (self.outer(lt[above]) if self.outer is not None
                          else self.v[-1] + (lt[above] - (self.u0 + (n - 1) * self.h)) * self.hi_slope)
        return out


def _make_table(x: np.ndarray, y: np.ndarray, n: int = 8192, clip: float | None = 1e24) -> _Table | None:
    """Table of ln x against ln y from samples of a monotonic map x -> y > 0.

    The fine table spans y in [1/clip, clip] (where the curvature of ln x(ln y) is); a
    coarse table over every finite sample serves the tails, linear extrapolation beyond.
    """
    ok = np.isfinite(y) & (y > 0) & np.isfinite(x) & (x > 0)
    x, y = x[ok], y[ok]
    outer = _make_table(x, y, 2048, None) if clip is not None else None
    if clip is not None:
        inner = (y > 1 / clip) & (y < clip)
        x, y = x[inner], y[inner]
    if x.size < 4:
        return outer
    order = np.argsort(y)
    lx, ly = np.log(x[order]), np.log(y[order])
    keep = np.concatenate([[True], np.diff(ly) > 0])
    lx, ly = lx[keep], ly[keep]
    if ly.size < 4:
        return outer
    u = np.linspace(ly[0], ly[-1], n)
    v = np.interp(u, ly, lx)
    h = float(u[1] - u[0])
    s = np.append(np.diff(v), 0.0)
    lo_slope = float((lx[1] - lx[0]) / (ly[1] - ly[0]))
    hi_slope = float((lx[-1] - lx[-2]) / (ly[-1] - ly[-2]))
    return _Table(float(u[0]), h, v, s, lo_slope, hi_slope, outer)


@dataclass
class Plan:
    """Everything :func:`evaluate` prepares once per law (cached; see :func:`prepare`)."""

    law: Law
    k0: float
    hi: float                  # right end of the domain (gamma < hi)
    m: float                   # right end of the odd domain (x_eff < m)
    sigma_max: float
    invertible: bool
    k: dict[str, _Kernel] = field(default_factory=dict)
    series_bound: float = 0.0        # the weak series' radius is below this (it is built on demand)
    _series_input: tuple | None = None   # (Taylor coefficients of both branches, k0) at 40 digits
    _series: Any = None                  # WeakSeries | None once built; the string "unbuilt" before
    closed: dict[str, Callable] | None = None
    closed_source: dict[str, str] = field(default_factory=dict)
    closed_trust: tuple[float, float] = (math.inf, -math.inf)
    _closed_error: float | None = None   # measured against mpmath on first use (closed_error)
    gamma_table: _Table | None = None
    gamma_edge_table: "_Table | _Lazy | None" = None
    x_table: _Table | None = None
    x_edge_table: "_Table | _Lazy | None" = None
    sigma_edge: float = math.inf   # sigma above which gamma is solved in y = hi - gamma
    dk_edge: float = math.inf      # Delta k above which x_eff is solved in z = m - x_eff
    dk_max: float = math.inf       # sup (f~' - k0) on (0, m)
    notes: list[str] = field(default_factory=list)
    profile: Any = None            # nsim_theory.existence.KnlProfile: set where k_nl is not monotonic

    def trusted_series_radius(self) -> float:
        return self.series.radius if self.series is not None else 0.0

    @property
    def series(self) -> WeakSeries | None:
        """The weak-regime series (built on first use: 40-digit series algebra)."""
        if self._series == "unbuilt":
            aR, aL, k0 = self._series_input
            try:
                with mpmath.workdps(40):
                    self._series = _weak_series(aR, aL, mpmath.mpf(k0), 22)
            except (ZeroDivisionError, ValueError):
                self._series = None
        return self._series

    @property
    def ratio_at_zero(self) -> float:
        """lim F_eff/sigma at sigma -> 0: from the leading terms while the series is unbuilt
        (a first F_eff away from 0 need not pay the 40-digit series algebra)."""
        if self._series == "unbuilt":
            got = _leading_ratio(*self._series_input, 22)
            if got is not None:
                return got
        return _ratio_at_zero(self.series)

    @property
    def closed_error(self) -> float:
        """Max relative error of the closed forms against 20-digit mpmath on their trusted
        interval (measured on first use: only error estimates need it)."""
        if self.closed is None:
            return math.inf
        if self._closed_error is None:
            self._closed_error = _closed_error_vs_mpmath(self, self.closed, *self.closed_trust)
        return self._closed_error


_PLANS: dict[tuple, Plan] = {}
_PLANS_LOCK = threading.Lock()


def prepare(law: Law | str, *, closed_form: str = "cheap") -> Plan:
    """Prepare (once per law, cached) the kernels, series, tables and closed form.

    ``closed_form``: ``"cheap"`` (default) inverts f and f~' only where x occurs once in
    them (no ``sympy.solve``); ``"symbolic"`` also tries
    :func:`nsim_theory.symbolic.closed_chain` (sympy.solve, up to 8 s); ``"none"``.
    Either way a closed form is used only on the stresses where it matched the root route.
    """
    if closed_form not in ("cheap", "symbolic", "none"):
        raise ValueError(f"closed_form must be 'cheap', 'symbolic' or 'none', got {closed_form!r}")
    law = as_law(law)
    key = (law._key(), closed_form)
    plan = _PLANS.get(key)
    if plan is None:
        with np.errstate(all="ignore"):
            plan = _build_plan(law, closed_form)
        with _PLANS_LOCK:
            if len(_PLANS) > 256:
                _PLANS.clear()
            _PLANS[key] = plan
    return plan


@dataclass
class _KernelForms:
    """One kernel of a law shape: its float64 candidate forms and its mpmath reference,
    compiled once as functions of (x, *parameters)."""

    expr: sp.Expr
    candidates: list[tuple[str, Callable]]
    mp: Callable
    notes: list[str]
    best: int | None = None    # index of the form chosen by the first law of this shape
    lock: Any = field(default_factory=threading.Lock)


@lru_cache(maxsize=512)
def _kernel_forms(expr: sp.Expr, params: tuple) -> _KernelForms:
    forms, notes = _candidates(expr)
    cands = []
    for c in forms:
        try:
            cands.append((str(c), _lambdify(c, params)))
        except Exception:  # a form numpy cannot print is not a candidate
            continue
    mp = sp.lambdify((X, *params), expr, modules="mpmath", dummify=True)
    return _KernelForms(expr, cands, mp, notes)


@lru_cache(maxsize=256)
def _kernel_exprs(fR: sp.Expr, fL: sp.Expr, k0: sp.Expr) -> dict[str, sp.Expr]:
    """The six kernels of the chain from the two branches (parameters as symbols)."""
    odd = (fR - fL.subs(X, -X)) / 2
    return {
        "f": fR, "D": classical_diff(fR) - k0, "d2f": classical_diff(fR, 2),
        "odd": odd, "G": classical_diff(odd) - k0, "d2odd": classical_diff(odd, 2),
    }


def _odd_plus(law: Law) -> sp.Expr:
    return (law.branch(+1) - law.branch(-1).subs(X, -X)) / 2


def _taylor(fn: Callable, n: int) -> list | None:
    """Taylor coefficients at 0 of an mpmath callable, None where it is not smooth there.

    mpmath at 60 digits, with coefficients at the rounding level of the differentiation
    (below 1e-48 of the largest) set to 0: such noise in, say, the x^2 coefficient of
    f' - k0 would swamp a true x^24 term at tiny x.
    """
    try:
        with mpmath.workdps(60):
            c = mpmath.taylor(fn, 0, n)
            if not all(isinstance(v, mpmath.mpf) and mpmath.isfinite(v) for v in c):
                return None
            tiny = max(abs(v) for v in c) * mpmath.mpf(10) ** -48
            return [mpmath.mpf(v) if abs(v) > tiny else mpmath.mpf(0) for v in c]
    except (ZeroDivisionError, ValueError, TypeError, OverflowError):
        return None


@lru_cache(maxsize=256)
def _taylor_program(expr: sp.Expr, params: tuple, n: int) -> tuple[Callable | None, str]:
    """The first n Taylor coefficients at 0 as one mpmath function of the parameters, from
    derivatives taken with the parameters as symbols (once per law shape, time limited)."""
    def derive():
        coeffs, d = [], expr
        for k in range(n):
            coeffs.append(d.subs(X, 0) / sp.factorial(k))
            d = sp.factor_terms(sp.diff(d, X))   # keeps (1 + x)^(n - k) n (n - 1)... from swelling
        if any(c.has(sp.nan, sp.zoo, sp.oo, -sp.oo) for c in coeffs):
            raise ValueError("not analytic at 0")
        return coeffs

    def compute():
        got = bounded(derive, seconds=3.0, what="Taylor coefficients (symbolic)")
        return (got.value, got.note), got.ok
    coeffs, note = cached_step("taylor", (expr, params, n), compute)
    if coeffs is None:
        return None, note
    return sp.lambdify(params, coeffs, modules="mpmath", dummify=True), note


def _taylor_of(expr: sp.Expr, law: Law, n: int) -> list | None:
    """Taylor coefficients at 0 of a branch of the law (40 digits): from its shape's symbolic
    program, else by mpmath's numerical differentiation."""
    program, _ = _taylor_program(expr, law._symbols, n)
    if program is not None:
        with mpmath.workdps(40):
            try:
                c = [mpmath.mpmathify(v) for v in program(*[mp_value(v) for v in law._exact])]
            except (ZeroDivisionError, ValueError, TypeError, OverflowError):
                return None
            return c if all(isinstance(v, mpmath.mpf) and mpmath.isfinite(v) for v in c) else None
    fn = bind_mpmath(sp.lambdify((X, *law._symbols), expr, modules="mpmath", dummify=True), law._exact)
    return _taylor(fn, n - 1)


def _edge_exprs(law: Law, exprs: dict[str, sp.Expr], names: tuple, end: float) -> tuple[dict, tuple, tuple, tuple]:
    """The kernels ``names`` in y = end - x, with the parameters they take.

    Near a pole the cancellation in ``end - (end - y)`` must happen symbolically: when the
    end is a parameter's value (the worm-like chain's L) it is that symbol; for a law without
    parameters the exact end; otherwise the kernels get the law's exact values first (one
    set of forms per law).
    """
    sym = next((s for s, v in zip(law._symbols, law._floats) if v == end), None)
    if sym is not None:
        return ({k + "_e": exprs[k].subs(X, sym - X) for k in names}, law._symbols, law._floats, law._exact)
    e_end = sp.Rational(repr(end))
    if not law._symbols:
        return {k + "_e": exprs[k].subs(X, e_end - X) for k in names}, (), (), ()
    return {k + "_e": law._num(exprs[k]).subs(X, e_end - X) for k in names}, (), (), ()


def _build_plan(law: Law, want_closed: str) -> Plan:
    from .laws import _is_zero
    lo, hi = law.domain
    m = min(-lo, hi)
    k0 = law.k0
    invertible = _d2odd_nonzero_at(law, min(m / 2, 0.5)) or not (not law.d2odd.has(X) and _is_zero(law.d2odd))
    plan = Plan(law, k0, hi, m, law.sigma_max, invertible)
    plan.notes.extend(law.notes)
    if not invertible:
        return plan
    profile = knl_profile(law)          # F_eff exists where k_lin has one preimage (FEFF_EXISTS)
    if profile.constant:                # linear odd part on the whole odd domain
        plan.invertible = False
        return plan
    plan.profile = None if profile.monotonic else profile
    fR_s, fL_s = law._branch_symbolic(+1), law._branch_symbolic(-1)
    exprs = _kernel_exprs(fR_s, fL_s, law._k0_symbolic)
    params, floats, exact = law._symbols, law._floats, law._exact
    forms = {k: _kernel_forms(e, params) for k, e in exprs.items()}
    NT = 28
    fR_t, fL_t = one_sided(fR_s, +1), one_sided(fL_s, -1)     # x*Abs(x): x**2 right, -x**2 left
    aR = _taylor_of(fR_t, law, NT + 3)
    aL = _taylor_of(fL_t, law, NT + 3) if fL_t != fR_t else aR
    taylors: dict[str, list | None] = {k: None for k in exprs}
    if aR is not None and aL is not None:
        with mpmath.workdps(40):   # at 53 bits, aR[i] - aL[i] of equal branches would leave ~1e-16
            o = [(aR[i] - (-1) ** i * aL[i]) / 2 for i in range(len(aR))]
            tiny = max(abs(v) for v in aR + aL) * mpmath.mpf(10) ** -48   # rounding noise of the two branches
            o = [v if abs(v) > tiny else mpmath.mpf(0) for v in o]
            der = lambda c, q: [mpmath.fprod(range(i + 1, i + q + 1)) * c[i + q] for i in range(len(c) - q)]  # noqa: E731
            dR, dO = der(aR, 1), der(o, 1)
            dR[0] = dO[0] = mpmath.mpf(0)
            taylors = {"f": aR[:NT], "D": dR[:NT], "d2f": der(aR, 2)[:NT], "odd": o[:NT], "G": dO[:NT],
                       "d2odd": der(o, 2)[:NT]}
        plan._series_input, plan._series = (aR, aL, k0), "unbuilt"
        plan.series_bound = _series_bound(aR, aL, k0, 22)
    # calibration grids: dense near 0, out to the edge of each variable's domain
    def grid_to(end):
        top = min(end, 1e3) if math.isfinite(end) else 1e3
        g = np.logspace(-14, np.log10(top), 150)
        return g[g < end]
    gx, gm = grid_to(hi), grid_to(m)
    for k, kf in forms.items():
        grid = gm if k in ("odd", "G", "d2odd") else gx
        plan.notes.extend(kf.notes)
        plan.k[k] = _calibrate(k, kf, floats, exact, taylors[k], grid)
    # edge forms: y = end - x
    for end, names in ((hi, ("f", "D", "d2f")), (m, ("odd", "G", "d2odd"))):
        if not math.isfinite(end):
            continue
        eexprs, eparams, efloats, eexact = _edge_exprs(law, exprs, names, end)
        ygrid = np.logspace(-12, np.log10(end / 2), 60)
        for k, ee in eexprs.items():
            kf = _kernel_forms(ee, eparams)
            plan.notes.extend(kf.notes)
            plan.k[k] = _calibrate(k, kf, efloats, eexact, None, ygrid)
    _build_tables(plan)
    if want_closed != "none":
        _build_closed(plan, symbolic=want_closed == "symbolic")
    return plan


def _d2odd_nonzero_at(law: Law, x: float) -> bool:
    """Whether f~''(x) is clearly nonzero at 30 digits (so f~ is not linear): one mpmath
    value instead of putting the parameter values into f~'' symbolically (a few ms per law)."""
    with mpmath.workdps(30):
        try:
            v = law.mp.d2odd(mpmath.mpf(x))
        except (ZeroDivisionError, ValueError, TypeError, OverflowError):
            return False
        return isinstance(v, mpmath.mpf) and mpmath.isfinite(v) and abs(v) > mpmath.mpf(10) ** -20


def _build_tables(plan: Plan) -> None:
    k = plan.k
    top = plan.hi / 2 if math.isfinite(plan.hi) else 1e6
    xs = np.logspace(-9, np.log10(top), 20000) if top > 1e-9 else np.array([])
    with np.errstate(all="ignore"):
        plan.gamma_table = _make_table(xs, k["f"](xs))
        mt = plan.m / 2 if math.isfinite(plan.m) else 1e6
        xm = np.logspace(-9, np.log10(mt), 20000)
        g = k["G"](xm)
        plan.x_table = _make_table(xm, g)
        if math.isfinite(plan.hi):
            plan.sigma_edge = float(k["f"](np.array([plan.hi / 2]))[0])
            plan.gamma_edge_table = _Lazy(lambda: _edge_table(k["f_e"], plan.hi))
        if math.isfinite(plan.m):
            plan.dk_edge = float(k["G"](np.array([plan.m / 2]))[0])
            plan.x_edge_table = _Lazy(lambda: _edge_table(k["G_e"], plan.m))
            gz = k["G_e"](np.logspace(-160, np.log10(plan.m / 2), 3000))   # bounded k_nl?
            top_g = gz[np.isfinite(gz)]
            if top_g.size and not np.any(np.isinf(gz)):
                plan.dk_max = float(np.max(top_g))


def _edge_table(kernel: _Kernel, end: float) -> _Table | None:
    ys = np.logspace(-40, np.log10(end / 2), 20000)
    return _make_table(ys, kernel(ys))


class _Lazy:
    """A table built on its first call: the edge tables serve only stresses near a finite
    end, which a law's first F_eff need not ask for (issue 15)."""

    def __init__(self, build: Callable[[], _Table | None]) -> None:
        self._build, self._table = build, None

    def __call__(self, lt: np.ndarray) -> np.ndarray:
        if self._build is not None:
            with np.errstate(all="ignore"):
                self._table, self._build = self._build(), None
        return self._table(lt)


# ---------------------------------------------------------------------------- closed form
def _stable_rewrite(e: sp.Expr) -> sp.Expr:
    """acosh(1 + t) -> log1p(t + sqrt(t (t + 2))), then expm1/log1p rewriting."""
    def fix(a):
        t = sp.expand(a.args[0] - 1)
        return _sp_log1p(t + sp.sqrt(t * (t + 2)))
    e = e.replace(lambda z: isinstance(z, sp.acosh), fix)
    return optimize(e, optims_c99)


def _invert_tree(expr: sp.Expr, target: sp.Expr) -> sp.Expr | None:
    """Solve expr(x) = target when x occurs once in expr (a chain of invertible maps)."""
    e, t = expr, target
    for _ in range(50):
        if e == X:
            return t
        if isinstance(e, sp.Add):
            dep = [a for a in e.args if a.has(X)]
            if len(dep) != 1:
                return None
            t = t - sp.Add(*[a for a in e.args if not a.has(X)])
            e = dep[0]
        elif isinstance(e, sp.Mul):
            dep = [a for a in e.args if a.has(X)]
            if len(dep) != 1:
                return None
            c = sp.Mul(*[a for a in e.args if not a.has(X)])
            t, e = t / c, dep[0]
            if c.is_negative:
                return None
        elif isinstance(e, sp.Pow) and not e.exp.has(X):
            t, e = t ** (1 / e.exp), e.base
        elif isinstance(e, sp.exp):
            t, e = sp.log(t), e.args[0]
        elif isinstance(e, sp.log):
            t, e = sp.exp(t), e.args[0]
        elif isinstance(e, sp.cosh):
            t, e = sp.acosh(t), e.args[0]
        elif isinstance(e, sp.sinh):
            t, e = sp.asinh(t), e.args[0]
        else:
            return None
    return None


@lru_cache(maxsize=256)
def _tree_closed_form(fR: sp.Expr, fL: sp.Expr, params: tuple, signs: tuple) -> tuple[dict | None, str]:
    """A closed form of the chain by inverting single-occurrence expressions (cheap, no solve),
    with the parameters as symbols of their values' signs; compiled as functions of
    (sigma, *params). Returns (forms or None, note)."""
    rep = dict(zip(params, signs))
    back = {v: k for k, v in rep.items() if isinstance(v, sp.Symbol)}
    fRs, fLs = fR.xreplace(rep), fL.xreplace(rep)
    odd = (fRs - fLs.subs(X, -X)) / 2

    def derive():
        gamma = _invert_tree(fRs, SIGMA)
        if gamma is None:
            return None
        k_lin = sp.simplify(sp.diff(fRs, X).subs(X, gamma))
        dodd = sp.diff(odd, X)
        if sp.count_ops(dodd) > 40:
            return None
        for form in (dodd, sp.simplify(dodd.rewrite(sp.cosh))):
            x_eff = _invert_tree(form, k_lin)
            if x_eff is not None:
                break
        else:
            return None
        oddf = sp.simplify(odd.rewrite(sp.sinh)) if odd.has(sp.exp) else odd
        feff = sp.simplify(oddf.subs(X, x_eff))
        exprs = {"feff": feff, "k_lin": k_lin, "x_eff": sp.simplify(x_eff)}
        return {k: (v.xreplace(back), _stable_rewrite(v).subs(SIGMA, X).xreplace(back)) for k, v in exprs.items()}

    def compute():
        got = bounded(derive, what="closed form (tree inversion)")
        return (got.value, got.note), got.ok
    exprs, note = cached_step("closed", (fR, fL, params, signs), compute)
    if exprs is None:
        return None, note
    return {k: (str(text), _lambdify(form, params)) for k, (text, form) in exprs.items()}, note


def _build_closed(plan: Plan, symbolic: bool = False) -> None:
    """Closed forms (ours, then the symbolic module's), each trusted where it was checked."""
    law = plan.law
    cands: list[tuple[str, dict, dict]] = []
    mine, note = _tree_closed_form(law._branch_symbolic(+1), law._branch_symbolic(-1), law._symbols, law._signs)
    if note:
        plan.notes.append(note)
    if mine:
        cands.append(("tree inversion", {k: _bind(fn, law._floats) for k, (_, fn) in mine.items()},
                      {k: s for k, (s, _) in mine.items()}))
    if symbolic:
        try:
            from . import symbolic
            chain = getattr(symbolic, "closed_chain", None) or getattr(symbolic, "closed_form")
            cf = chain(law, seconds=8.0)
            if cf is not None and not isinstance(cf, sp.Basic) and cf.feff is not None and cf.k_lin is not None and cf.x_eff is not None:
                exprs = {"feff": cf.feff, "k_lin": cf.k_lin, "x_eff": cf.x_eff}
                fns = {k: _lambdify(_stable_rewrite(e).subs(SIGMA, X)) for k, e in exprs.items()}
                cands.append(("nsim_theory.symbolic.closed_form", fns, {k: str(v) for k, v in exprs.items()}))
        except Exception as exc:
            plan.notes.append(f"closed form (symbolic) failed: {exc}")
    if not cands:
        return
    # the reference: the root route (its kernels were checked against mpmath above)
    top = min(plan.sigma_max, 1e300)
    sg = np.logspace(-14, np.log10(top), 160)
    if math.isfinite(plan.sigma_max):
        sg = sg[sg < plan.sigma_max * (1 - 1e-9)]
    with np.errstate(all="ignore"):
        f_, k_, x_, st, _, _ = _root(plan, sg, False)
    # a closed form is trusted where it matches the root route to _CLOSED_MATCH (its own error
    # against mpmath is measured when an error estimate first asks for it: Plan.closed_error)
    keep = st == OK
    if keep.sum() < 5:
        return
    sg = sg[keep]
    ref = np.stack([f_[keep], k_[keep], x_[keep]], axis=1)
    tol = _CLOSED_MATCH
    for source, fns, texts in cands:
        try:
            vals = np.stack([fns["feff"](sg.copy()), fns["k_lin"](sg.copy()), fns["x_eff"](sg.copy())], axis=1)
        except Exception:
            continue
        with np.errstate(all="ignore"):
            err = np.max(np.abs(vals - ref) / np.abs(ref), axis=1)
        err = np.where(np.isfinite(err), err, np.inf)
        good = err <= tol
        if not good.any():
            continue
        # the longest run of good grid points
        best, run, start, best_start = 0, 0, 0, 0
        for i, g in enumerate(good):
            run = run + 1 if g else 0
            if run == 1:
                start = i
            if run > best:
                best, best_start = run, start
        if best < 3:
            continue
        i0, i1 = best_start, best_start + best - 1
        lo_t = 0.0 if i0 == 0 else float(sg[i0])
        hi_t = float(sg[i1])   # beyond the checked range the root route takes over
        plan.closed = fns
        plan.closed_source = texts | {"source": source}
        plan.closed_trust = (lo_t, hi_t)
        return


def _closed_error_vs_mpmath(plan: Plan, fns: dict, lo: float, hi: float, points: int = 16) -> float:
    """Max relative error of the closed forms against 20-digit mpmath inside [lo, hi]."""
    from .exact import feff_exact
    worst = EPS
    for s in np.logspace(math.log10(max(lo, 1e-14)), math.log10(hi), points):
        try:
            p = feff_exact(plan.law, float(s), digits=20)
        except NsimError:
            continue
        arr = np.array([s])
        for name, ref in (("feff", p.feff), ("k_lin", p.k_lin), ("x_eff", p.x_eff)):
            ref = float(ref)
            if ref != 0 and math.isfinite(ref):
                worst = max(worst, abs(float(fns[name](arr)[0]) - ref) / abs(ref))
    return worst


# ---------------------------------------------------------------------------- inversions
def _newton(fun: Callable, dfun: Callable, target: np.ndarray, x0: np.ndarray,
            lo_end: float, hi_end: float, fast_steps: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve fun(x) = target for x in (lo_end, hi_end), fun increasing; arrays at once.

    A few plain Newton steps from ``x0`` first, accepted where the step sizes show
    quadratic convergence below float64 resolution; the rest by Newton safeguarded with
    a bracket (grown geometrically, then bisection whenever Newton would leave it).
    Returns (x, converged, estimated relative error).
    """
    x = x0.copy()
    dt = x.dtype
    eps = float(np.finfo(dt).eps)
    steps = []
    with np.errstate(all="ignore"):
        for _ in range(fast_steps):
            step = (fun(x) - target) / dfun(x)
            x = x - step
            steps.append(step)
        s1, s2 = np.abs(steps[-2]), np.abs(steps[-1])
        # quadratic convergence: the next correction is about s2^2/s1^2 * s2 (ratio form: no underflow)
        q = s2 / s1
        est = q * q * s2 / np.abs(x)
        done = (q < 0.5) & (est <= eps) & (x > lo_end) & (x < hi_end) & np.isfinite(x) & (s1 > 0)
        est = np.where(done, eps, np.inf)
    if done.all():
        return x, done, est
    idx = np.flatnonzero(~done)
    xs, cs, es = _safeguarded(fun, dfun, target[idx], np.where(np.isfinite(x0[idx]), x0[idx], 0.0),
                              lo_end, hi_end, eps)
    x[idx], done[idx], est[idx] = xs, cs, es
    return x, done, est


def _safeguarded(fun, dfun, target, x0, lo_end, hi_end, eps, max_iter: int = 400):
    n = target.size
    dt = target.dtype
    lo = np.full(n, lo_end, dtype=dt)
    hi = np.full(n, hi_end, dtype=dt)
    converged = np.zeros(n, bool)
    est = np.full(n, np.inf)
    with np.errstate(all="ignore"):
        # grow a bracket above x0 on an infinite side: double until fun >= target
        if math.isinf(hi_end):
            b = np.where((x0 > lo_end) & np.isfinite(x0), x0, 1.0) * 2 + 1e-300
            for _ in range(2200):
                gb = fun(b) - target
                need = ~(gb >= 0)
                if not need.any():
                    break
                lo = np.where(need & (gb < 0), np.maximum(lo, b), lo)
                b = np.where(need, b * 2, b)
                b = np.where(np.isfinite(b), b, np.finfo(dt).max)
            hi = b
        x = np.where((x0 > lo) & (x0 < hi), x0, lo + (hi - lo) / 2)
        act = np.arange(n)
        for _ in range(max_iter):
            xa = x[act]
            r = fun(xa) - target[act]
            slope = dfun(xa)
            lo_a = np.where(r < 0, xa, lo[act])
            hi_a = np.where(r > 0, xa, hi[act])
            lo[act], hi[act] = lo_a, hi_a
            usable = np.isfinite(slope) & (slope > 0) & np.isfinite(r)
            step = np.where(usable, r / np.where(usable, slope, 1), np.inf)
            xn = xa - step
            bad = ~((xn > lo_a) & (xn < hi_a)) | ~np.isfinite(xn)
            wide = (lo_a > 0) & (hi_a > 4 * lo_a) & np.isfinite(hi_a)
            mid = np.where(wide, np.sqrt(lo_a * hi_a), lo_a + (hi_a - lo_a) / 2)
            xn = np.where(bad, mid, xn)
            tiny = ((~bad & (np.abs(xn - xa) <= 2 * eps * np.abs(xn)))
                    | (hi_a - lo_a <= 4 * eps * np.abs(hi_a)) | (r == 0))
            x[act] = xn
            fin = tiny
            est[act[fin]] = np.maximum(2 * eps, np.abs(step[fin] / xn[fin]) ** 2)
            converged[act[fin]] = True
            act = act[~fin]
            if act.size == 0:
                break
    return x, converged, est


# ---------------------------------------------------------------------------- evaluation
def evaluate(law: Law | str, sigma: Any, *, errors: str = "raise", estimate_error: bool = False,
             method: str = "auto") -> FeffArrays:
    """F_eff, k_lin and x_eff at every stress of ``sigma`` (any shape), in float64.

    Parameters
    ----------
    law
        A :class:`~nsim_theory.laws.Law`, catalog name or expression.
    sigma
        Stresses (array-like). Negative, NaN or out-of-range entries are invalid points.
    errors
        ``"raise"``: the first invalid point raises its typed error (DomainError,
        NotInvertibleError, ConvergenceError). ``"flag"``: invalid points get a nonzero
        ``status`` and NaN values.
    estimate_error
        Also return a per-point estimate of the relative error of F_eff; points above
        :data:`TARGET_RTOL` are flagged ``LOW_ACCURACY`` (their value is kept).
    method
        ``"auto"`` (the most accurate route per point) or one route forced everywhere:
        ``"series"``, ``"closed"``, ``"root"`` (for the stability map).
    """
    if errors not in ("raise", "flag"):
        raise ValueError(f"errors must be 'raise' or 'flag', got {errors!r}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    law = _as_law_cached(law)
    s = np.asarray(sigma, dtype=float)
    shape = s.shape
    flat = np.ascontiguousarray(s.ravel())
    plan = prepare(law)
    if method == "series" and plan.series is None:
        raise NotInvertibleError(f"{law.name}: no weak-regime series (f is not analytic at 0, "
                                 "or k_lin - k0 / k_nl - k0 does not start with a positive term)")
    if method == "closed" and plan.closed is None:
        raise NotInvertibleError(f"{law.name}: no closed form of F_eff was found (or none that "
                                 "survives its float64 check); use method='root'")
    n = flat.size
    feff = np.empty(n)
    k_lin = np.empty(n)
    x_eff = np.empty(n)
    status = np.zeros(n, np.int8)
    route = np.empty(n, np.int8)
    est = np.empty(n) if estimate_error else None
    with np.errstate(all="ignore"):
        for a in range(0, n, _CHUNK):
            b = min(n, a + _CHUNK)
            _evaluate_block(plan, flat[a:b], feff[a:b], k_lin[a:b], x_eff[a:b], status[a:b], route[a:b],
                            None if est is None else est[a:b], method)
    if est is not None:
        low = (status == OK) & ~(est <= TARGET_RTOL)
        status[low] = LOW_ACCURACY
    res = FeffArrays(flat.reshape(shape), feff.reshape(shape), k_lin.reshape(shape), x_eff.reshape(shape),
                     status.reshape(shape), route.reshape(shape),
                     None if est is None else est.reshape(shape), law.name, method, tuple(plan.notes),
                     plan.ratio_at_zero)
    if errors == "raise":
        _raise_first(res, law)
    return res


def _ratio_at_zero(ws: "WeakSeries | None") -> float:
    """lim F_eff/sigma at 0 from F_eff ~ c sigma^p: inf (p < 1), c (p = 1), 0 (p > 1)."""
    if ws is None or ws.leading_power < 1:
        return math.inf
    return float(ws.leading_coefficient) if ws.leading_power == 1 else 0.0


_STRING_LAWS: dict[str, Law] = {}


def _as_law_cached(law: Law | str | sp.Expr) -> Law:
    """as_law, but a catalog name or expression string is built once."""
    if isinstance(law, str):
        got = _STRING_LAWS.get(law)
        if got is None:
            got = _STRING_LAWS.setdefault(law, as_law(law)) if len(_STRING_LAWS) < 256 else as_law(law)
        return got
    return as_law(law)


def _raise_first(res: FeffArrays, law: Law) -> None:
    bad = (res.status != OK) & (res.status != LOW_ACCURACY)
    if not bad.any():
        return
    flat = res.status.ravel()
    i = int(np.flatnonzero(bad.ravel())[0])
    code = int(flat[i])
    count = int(bad.sum())
    s = float(res.sigma.ravel()[i])
    more = f" ({count - 1} more invalid point(s); pass errors='flag' to get them flagged)" if count > 1 else ""
    raise _STATUS_ERROR[code](f"{law.name}: sigma = {s:.6g} (index {i}): {STATUS_MESSAGES[code]}{more}")


def _evaluate_block(plan: Plan, s, feff, k_lin, x_eff, status, route, est, method) -> None:
    feff.fill(np.nan)
    k_lin.fill(np.nan)
    x_eff.fill(np.nan)
    route.fill(NONE)
    if est is not None:
        est.fill(np.inf)
    if not plan.invertible:
        status.fill(NOT_INVERTIBLE)
        status[np.isnan(s)] = NOT_A_NUMBER
        return
    status[np.isnan(s)] = NOT_A_NUMBER
    status[s < 0] = NEGATIVE
    status[s >= plan.sigma_max] = BEYOND_RANGE
    zero = s == 0
    if zero.any():
        feff[zero] = 0.0
        k_lin[zero] = plan.k0
        x_eff[zero] = 0.0
        route[zero] = ZERO
        if est is not None:
            est[zero] = 0.0
    valid = (status == OK) & ~zero
    if method == "auto":
        # a closed form where it was checked, else the series inside its radius, else roots
        lo_t, hi_t = plan.closed_trust
        use_closed = valid & (s >= lo_t) & (s <= hi_t) if plan.closed is not None else np.zeros_like(valid)
        rest = valid & ~use_closed
        near0 = rest & (s <= plan.series_bound)   # only then can the series serve: build it
        use_series = rest & (s <= plan.trusted_series_radius()) if near0.any() else np.zeros_like(rest)
        use_root = rest & ~use_series
    else:
        use_series = valid if method == "series" else np.zeros_like(valid)
        use_closed = valid if method == "closed" else np.zeros_like(valid)
        use_root = valid if method == "root" else np.zeros_like(valid)
    if use_closed.all():      # the fast path: one closed form over the whole block
        _closed(plan, s, feff, k_lin, x_eff, route, est)
    elif use_closed.any():
        _scatter(plan, _closed, s, use_closed, feff, k_lin, x_eff, route, est)
    if use_series.any():
        _scatter(plan, _series, s, use_series, feff, k_lin, x_eff, route, est)
    if use_root.any():
        idx = np.flatnonzero(use_root)
        out = _root(plan, s[idx], est is not None)
        f_, k_, x_, st_, r_, e_ = out
        feff[idx], k_lin[idx], x_eff[idx], status[idx], route[idx] = f_, k_, x_, st_, r_
        if est is not None:
            est[idx] = e_
    if plan.profile is not None:        # k_nl not monotonic: the preimage of k_lin must be unique
        which = plan.profile.index(k_lin - plan.k0)
        amb = (status == OK) & ~zero & (which < 0)
        status[amb & (which == -2)] = NOT_INVERTIBLE
        status[amb & (which == -1)] = BEYOND_KNL
        feff[amb] = k_lin[amb] = x_eff[amb] = np.nan
        route[amb] = NONE
        if est is not None:
            est[amb] = np.inf
    # a value that did not come out finite is flagged, never passed on silently
    bad = (status == OK) & ~(np.isfinite(feff) & np.isfinite(x_eff) & np.isfinite(k_lin))
    if bad.any():
        status[bad] = OVERFLOW
        route[bad] = NONE
        feff[bad] = k_lin[bad] = x_eff[bad] = np.nan
        if est is not None:
            est[bad] = np.inf


def _scatter(plan, fn, s, mask, feff, k_lin, x_eff, route, est) -> None:
    idx = np.flatnonzero(mask)
    sub = s[idx]
    f_, k_, x_, r_ = np.empty_like(sub), np.empty_like(sub), np.empty_like(sub), np.empty(sub.size, np.int8)
    e_ = np.empty_like(sub) if est is not None else None
    fn(plan, sub, f_, k_, x_, r_, e_)
    feff[idx], k_lin[idx], x_eff[idx], route[idx] = f_, k_, x_, r_
    if est is not None:
        est[idx] = e_


def _closed(plan: Plan, s, feff, k_lin, x_eff, route, est) -> None:
    c = plan.closed
    feff[:] = c["feff"](s)
    k_lin[:] = c["k_lin"](s)
    x_eff[:] = c["x_eff"](s)
    route.fill(CLOSED)
    if est is not None:
        lo_t, hi_t = plan.closed_trust
        inside = (s >= lo_t) & (s <= hi_t)
        est[:] = np.where(inside, 4 * plan.closed_error, np.inf)


def _series(plan: Plan, s, feff, k_lin, x_eff, route, est) -> None:
    ws = plan.series
    feff[:] = _eval_tau_series(ws.feff, ws.p, s)
    x_eff[:] = _eval_tau_series(ws.x_eff, ws.p, s)
    k_lin[:] = plan.k0 + _horner(ws.dk, s)
    route.fill(SERIES)
    if est is not None:
        nz = np.flatnonzero(ws.feff)
        tail = nz[1:][-2:]      # the last two terms after the leading one (none: the series terminates)
        tau = s ** (1.0 / ws.p)
        trunc = sum(np.abs(ws.feff[j]) * tau ** j for j in tail)
        est[:] = trunc / np.abs(feff) + 8 * EPS


def _root(plan: Plan, s: np.ndarray, want_est: bool, dtype=float):
    """The map-by-map route for stresses s (all valid, > 0); long double retry on overflow."""
    out = _root_typed(plan, s.astype(dtype), want_est)
    f_, k_, x_, st, r_, e_ = out[:6]
    # float64 range trouble (a value or a derivative overflowing) or a stall: retry wider
    over = (((st == OK) & ~(np.isfinite(f_) & np.isfinite(k_) & np.isfinite(x_) & (out[6] <= 1e-13)))
            | (st == NOT_CONVERGED))
    if over.any() and dtype is float and np.finfo(np.longdouble).max > np.finfo(float).max:
        i = np.flatnonzero(over)
        g = _root_typed(plan, s[i].astype(np.longdouble), want_est)
        took = g[3] == OK            # keep the float64 outcome (flagged later) where the retry fails too
        j = i[took]
        with np.errstate(over="ignore"):
            vals = [v[took].astype(float) for v in g[:3]]
        f_[j], k_[j], x_[j] = vals
        st[j] = OK
        r_[j] = EXTENDED
        if e_ is not None:
            e_[j] = g[5][took]
    return f_, k_, x_, st, r_, e_


def _root_typed(plan: Plan, s: np.ndarray, want_est: bool):
    k = plan.k
    n = s.size
    eps = float(np.finfo(s.dtype).eps)
    status = np.zeros(n, np.int8)
    route = np.full(n, ROOT, np.int8)
    gamma = np.empty_like(s)
    gvar = np.empty_like(s)      # the variable gamma was solved in (gamma, or y = hi - gamma)
    err_g = np.zeros(n)
    ls = np.log(s)
    # --- gamma = f^-1(sigma), in gamma or near a finite end in y = hi - gamma
    edge = s > plan.sigma_edge
    near = ~edge
    if near.any():
        i = np.flatnonzero(near)
        g0 = np.exp(plan.gamma_table(ls[i])) if plan.gamma_table is not None else s[i] / plan.k0
        g0 = g0.astype(s.dtype)
        if math.isfinite(plan.hi):
            g0 = np.minimum(g0, plan.hi * 0.75)
        x, conv, e = _newton(k["f"], lambda x: plan.k0 + k["D"](x), s[i], g0, 0.0,
                             plan.hi if math.isfinite(plan.hi) else math.inf)
        gamma[i] = x
        gvar[i] = x
        err_g[i] = e
        status[i[~conv]] = NOT_CONVERGED
    dk = np.empty_like(s)
    d2 = np.empty(n, _WIDE) if want_est else None
    if near.any():
        i = np.flatnonzero(near)
        dk[i] = k["D"](gamma[i])
        if want_est:
            d2[i] = k["d2f"](gamma[i].astype(_WIDE))
    if edge.any():
        i = np.flatnonzero(edge)
        y0 = np.exp(plan.gamma_edge_table(ls[i])).astype(s.dtype)
        y0 = np.minimum(y0, plan.hi / 2)
        fe = k["f_e"]
        y, conv, e = _newton(lambda y: -fe(y), lambda y: plan.k0 + k["D_e"](y), -s[i], y0, 0.0, plan.hi)
        gamma[i] = plan.hi - y
        gvar[i] = y
        err_g[i] = e
        status[i[~conv]] = NOT_CONVERGED
        dk[i] = k["D_e"](y)
        if want_est:
            d2[i] = k["d2f_e"](y.astype(_WIDE))
        route[i] = EDGE
    k_lin = plan.k0 + dk
    # k_lin - k0 below the normal range of this dtype (f' - k0 ~ gamma^8 at tiny stress):
    # not a softened spring, an unresolved one; _root retries it in long double
    # (a gap of exactly 0 at a gamma no power gamma^ell with ell < 16 underflows is a linear piece)
    under = (status == OK) & (dk >= 0) & (dk < np.finfo(s.dtype).tiny) & ((dk > 0) | (gamma < 1e-20))
    status[under] = NOT_CONVERGED
    soft = (status == OK) & ~(dk > 0)
    status[soft] = SOFTENED
    beyond = (status == OK) & np.isfinite(dk) & (dk >= plan.dk_max)   # inf: overflow, retried
    status[beyond] = BEYOND_KNL
    # --- x_eff = (f~')^-1(k_lin): solve f~'(x) - k0 = Delta k
    x_eff = np.full_like(s, np.nan)
    feff = np.full_like(s, np.nan)
    err_x = np.zeros(n)
    xvar = np.ones_like(s)        # x_eff, or z = m - x_eff near the edge
    good = status == OK
    ldk = np.log(np.where(good, dk, 1.0))
    ok_near = good & ~(dk > plan.dk_edge)
    ok_edge = good & (dk > plan.dk_edge)
    dG = np.empty(n, _WIDE) if want_est else None
    if ok_near.any():
        i = np.flatnonzero(ok_near)
        # no table where f~' - k0 is never positive on the sampled range (k_nl flat, then falling)
        x0 = (np.exp(plan.x_table(ldk[i])) if plan.x_table is not None else np.ones(i.size)).astype(s.dtype)
        if math.isfinite(plan.m):
            x0 = np.minimum(x0, plan.m * 0.75)
        if plan.profile is None:
            x, conv, e = _newton(k["G"], k["d2odd"], dk[i], x0, 0.0, plan.m if math.isfinite(plan.m) else math.inf)
        else:
            x, conv, e = _solve_on_pieces(plan, dk[i], x0, plan.k0 + dk[i])
            status[i[x < -1.5]] = NOT_INVERTIBLE
            status[i[(x < 0) & (x > -1.5)]] = BEYOND_KNL
            x = np.where(x < 0, np.nan, x)
        x_eff[i] = x
        xvar[i] = x
        err_x[i] = e
        status[i[~conv]] = NOT_CONVERGED
        feff[i] = k["odd"](x)
        if want_est:
            dG[i] = k["d2odd"](x.astype(_WIDE))
    if ok_edge.any():
        i = np.flatnonzero(ok_edge)
        z0 = np.minimum(np.exp(plan.x_edge_table(ldk[i])).astype(s.dtype), plan.m / 2)
        ge = k["G_e"]
        z, conv, e = _newton(lambda z: -ge(z), k["d2odd_e"], -dk[i], z0, 0.0, plan.m)
        x_eff[i] = plan.m - z
        xvar[i] = z
        err_x[i] = e
        status[i[~conv]] = NOT_CONVERGED
        feff[i] = k["odd_e"](z)
        if want_est:
            dG[i] = k["d2odd_e"](z.astype(_WIDE))
        route[i] = EDGE
    bad = status != OK
    feff[bad] = np.nan
    x_eff[bad] = np.nan
    k_lin[bad] = np.nan
    route[bad] = NONE
    est = None
    if want_est:
        est = _propagate(plan, s, gvar, dk, d2, xvar, feff, dG, err_g, err_x, edge, ok_edge, eps)
        est[bad] = np.inf
    return feff, k_lin, x_eff, status, route, est, np.where(bad, 0.0, err_g + err_x)


def _solve_on_pieces(plan: Plan, dk: np.ndarray, x0: np.ndarray, k_lin: np.ndarray):
    """(f~')^-1 where k_nl is not monotonic: each stiffness on the one piece holding it.

    Returns (x, converged, error) with x = -2 where the preimage is not unique, -1 where
    there is none (the caller flags them)."""
    G, dG = plan.k["G"], plan.k["d2odd"]
    which = plan.profile.index(dk)
    x = np.where(which == -2, -2.0, -1.0).astype(dk.dtype)
    conv = np.zeros(dk.size, bool)
    err = np.full(dk.size, np.inf)
    for j, piece in enumerate(plan.profile.pieces):
        sel = np.flatnonzero(which == j)
        if sel.size == 0:
            continue
        a, b = piece.a, piece.b
        start = np.clip(x0[sel], a + 0.25 * (min(b, 4 * a + 1) - a), None)
        start = np.minimum(start, a + 0.75 * (b - a)) if math.isfinite(b) else start
        if piece.rising:
            xs, cs, es = _newton(G, dG, dk[sel], start, a, b)
        else:
            xs, cs, es = _newton(lambda x: -G(x), lambda x: -dG(x), -dk[sel], start, a, b)
        x[sel], conv[sel], err[sel] = xs, cs, es
    conv[which < 0] = True     # flagged by the caller, not a convergence failure
    return x, conv, np.where(which < 0, 0.0, err)


def _propagate(plan, s, var, dk, d2, xvar, F, dG, err_g, err_x, edge, xe, eps):
    """First-order propagation of kernel and solver errors through the four maps."""
    k = plan.k
    s, var, dk, xvar, F = (np.asarray(a, dtype=_WIDE) for a in (s, var, dk, xvar, F))
    with np.errstate(all="ignore"):
        kl = plan.k0 + dk
        kf = np.where(edge, k.get("f_e", k["f"]).error_at(var), k["f"].error_at(var))
        kd = np.where(edge, k.get("D_e", k["D"]).error_at(var), k["D"].error_at(var))
        rel_var = err_g + (kf + 2 * eps) * s / (kl * var)
        rel_dk = kd + np.abs(d2 * var / dk) * rel_var
        kg = np.where(xe, k.get("G_e", k["G"]).error_at(xvar), k["G"].error_at(xvar))
        ko = np.where(xe, k.get("odd_e", k["odd"]).error_at(xvar), k["odd"].error_at(xvar))
        rel_x = err_x + np.abs(dk / (dG * xvar)) * (rel_dk + kg + 2 * eps)
        slope = plan.k0 + dk   # f~'(x_eff) = k_lin
        est = ko + 2 * eps + np.abs(slope * xvar / F) * rel_x
    return np.where(np.isfinite(est), est, np.inf).astype(float)
