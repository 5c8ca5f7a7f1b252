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
from typing import Any, Callable

import mpmath
import numpy as np
import sympy as sp
from sympy.codegen.cfunctions import log1p as _sp_log1p
from sympy.codegen.rewriting import optimize, optims_c99

from .errors import ConvergenceError, DomainError, LawError, NotInvertibleError, NsimError
from .laws import Law, X, as_law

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
    of ``feff`` (None unless asked for).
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
    ns = M // p + 2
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
    """A float64 kernel with its Taylor blend: taylor(x) below ``switch``, direct above."""

    name: str
    direct: Callable
    taylor: np.ndarray | None
    switch: float
    error: float          # max relative error measured against mpmath on the grid
    source: str = ""

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.taylor is None or self.switch <= 0:
            return self.direct(x)
        out = self.direct(x)
        small = x < self.switch
        if np.any(small):
            out[small] = _horner(self.taylor, x[small])
        return out


def _lambdify(expr: sp.Expr) -> Callable:
    fn = sp.lambdify(X, expr, modules="numpy")
    if not expr.has(X):
        c = float(expr)
        return lambda x, _c=c: np.full(np.shape(x), _c)
    def wrapped(x, _fn=fn):
        return np.asarray(_fn(x), dtype=np.result_type(x, float))
    wrapped.__doc__ = f"{expr}"
    return wrapped


def _candidates(expr: sp.Expr) -> list[sp.Expr]:
    """Algebraically equal forms of expr, cheapest first, tried against mpmath."""
    out = [expr]
    def add(e):
        if e is not None and all(e != o for o in out):
            out.append(e)
    try:
        add(optimize(expr, optims_c99))
        if expr.is_polynomial(X):
            add(sp.horner(sp.expand(expr), X))
        elif sp.count_ops(expr) < 60 and expr.is_rational_function(X):
            c = sp.cancel(expr)
            n, d = sp.fraction(c)
            add(sp.horner(sp.expand(n), X) / sp.horner(sp.expand(d), X) if n.is_polynomial(X) else c)
        elif sp.count_ops(expr) < 60:
            add(optimize(sp.simplify(expr.rewrite(sp.cosh)), optims_c99))
    except Exception:  # a rewrite sympy cannot do is simply not a candidate
        pass
    return out


def _score(e: np.ndarray) -> tuple[int, float]:
    fin = e[np.isfinite(e)]
    return (int(e.size - fin.size), float(np.max(fin, initial=0.0)))


def _calibrate(name: str, expr: sp.Expr, mp_fn: Callable, taylor: list | None, grid: np.ndarray,
               relative_to: Callable | None = None) -> _Kernel:
    """Pick the form and Taylor switch point of one kernel by measuring it on ``grid``."""
    with mpmath.workdps(90):   # the kernels' own cancellation must not reach the reference
        ref = []
        for x in grid:
            try:
                v = mp_fn(mpmath.mpf(float(x)))
                ref.append(float(v) if isinstance(v, mpmath.mpf) and mpmath.isfinite(v) else math.nan)
            except (ZeroDivisionError, ValueError, OverflowError, TypeError):
                ref.append(math.nan)
    ref = np.array(ref)
    good = np.isfinite(ref) & (ref != 0)
    scale = np.abs(ref)

    def err(vals):
        e = np.full(grid.shape, np.inf)
        with np.errstate(all="ignore"):
            e[good] = np.abs(vals[good] - ref[good]) / scale[good]
        e[~good] = 0.0
        return np.where(np.isfinite(e), e, np.inf)

    best = None
    for cand in _candidates(expr):
        try:
            fn = _lambdify(cand)
            e = err(fn(grid.copy()))
        except Exception:
            continue
        if best is None or _score(e) < _score(best[2]):
            best = (cand, fn, e)
    if best is None:
        raise LawError(f"the kernel {name} = {expr} cannot be evaluated in float64")
    cand, fn, e_direct = best
    tc = None
    switch = 0.0
    total = e_direct
    if taylor is not None:
        tc = np.array([float(c) for c in taylor])
        e_tay = err(_horner(tc, grid.copy()))
        # split index i: Taylor on grid[:i], direct on grid[i:]; minimise the worst error
        ed = np.where(np.isfinite(e_direct), e_direct, 1.0)
        worst = [(max(np.max(e_tay[:i], initial=0.0), np.max(ed[i:], initial=0.0)),
                  float(np.sum(e_tay[:i]) + np.sum(ed[i:]))) for i in range(grid.size + 1)]
        i = min(range(len(worst)), key=worst.__getitem__)
        worst = [w[0] for w in worst]
        if i > 0 and (worst[i] < 0.5 * _score(e_direct)[1] or _score(e_direct)[0]):
            switch = float(grid[i - 1]) if i == grid.size else float(np.sqrt(grid[i - 1] * grid[i]))
            total = np.concatenate([e_tay[:i], e_direct[i:]])
        else:
            tc = None
    finite = total[np.isfinite(total)]
    # the grid samples the error; between its points a kernel with cancellation can do a few
    # times worse, so the estimate carries a safety factor
    error = _KERNEL_SAFETY * float(np.max(finite)) if finite.size else math.inf
    return _Kernel(name, fn, tc, switch, max(error, EPS), str(cand))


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
    series: WeakSeries | None = None
    closed: dict[str, Callable] | None = None
    closed_source: dict[str, str] = field(default_factory=dict)
    closed_trust: tuple[float, float] = (math.inf, -math.inf)
    closed_error: float = math.inf
    gamma_table: _Table | None = None
    gamma_edge_table: _Table | None = None
    x_table: _Table | None = None
    x_edge_table: _Table | None = None
    sigma_edge: float = math.inf   # sigma above which gamma is solved in y = hi - gamma
    dk_edge: float = math.inf      # Delta k above which x_eff is solved in z = m - x_eff
    dk_max: float = math.inf       # sup (f~' - k0) on (0, m)
    notes: list[str] = field(default_factory=list)

    def trusted_series_radius(self) -> float:
        return self.series.radius if self.series is not None else 0.0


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


def _odd_plus(law: Law) -> sp.Expr:
    return (law.branch(+1) - law.branch(-1).subs(X, -X)) / 2


def _taylor(expr: sp.Expr, n: int) -> list | None:
    """Taylor coefficients at 0 (mpmath, 40 digits), None where the expression is not smooth there."""
    fn = sp.lambdify(X, expr, modules="mpmath")
    try:
        with mpmath.workdps(40):
            c = mpmath.taylor(fn, 0, n)
            if not all(isinstance(v, mpmath.mpf) and mpmath.isfinite(v) for v in c):
                return None
            return [mpmath.mpf(v) for v in c]
    except (ZeroDivisionError, ValueError, TypeError, OverflowError):
        return None


def _build_plan(law: Law, want_closed: str) -> Plan:
    lo, hi = law.domain
    m = min(-lo, hi)
    k0 = law.k0
    d2odd = law.d2odd
    invertible = not (not d2odd.has(X) and sp.simplify(d2odd) == 0)
    plan = Plan(law, k0, hi, m, law.sigma_max, invertible)
    if not invertible:
        return plan
    fR, fL = law.branch(+1), law.branch(-1)
    odd = _odd_plus(law)
    exprs = {
        "f": fR, "D": sp.diff(fR, X) - law._k0, "d2f": sp.diff(fR, X, 2),
        "odd": odd, "G": sp.diff(odd, X) - law._k0, "d2odd": sp.diff(odd, X, 2),
    }
    NT = 28
    aR = _taylor(fR, NT + 2)
    aL = _taylor(fL, NT + 2) if fL != fR else aR
    taylors: dict[str, list | None] = {k: None for k in exprs}
    if aR is not None and aL is not None:
        o = [(aR[i] - (-1) ** i * aL[i]) / 2 for i in range(len(aR))]
        der = lambda c, q: [mpmath.fprod(range(i + 1, i + q + 1)) * c[i + q] for i in range(len(c) - q)]  # noqa: E731
        dR, dO = der(aR, 1), der(o, 1)
        dR[0] = dO[0] = mpmath.mpf(0)
        taylors = {"f": aR[:NT], "D": dR[:NT], "d2f": der(aR, 2)[:NT], "odd": o[:NT], "G": dO[:NT],
                   "d2odd": der(o, 2)[:NT]}
        try:
            with mpmath.workdps(40):
                plan.series = _weak_series(aR, aL, mpmath.mpf(k0), 22)
        except (ZeroDivisionError, ValueError):
            plan.series = None
    # calibration grids: dense near 0, out to the edge of each variable's domain
    def grid_to(end):
        top = min(end, 1e3) if math.isfinite(end) else 1e3
        g = np.logspace(-14, np.log10(top), 150)
        return g[g < end]
    gx, gm = grid_to(hi), grid_to(m)
    mpf_of = {k: sp.lambdify(X, e, modules="mpmath") for k, e in exprs.items()}
    for k, e in exprs.items():
        grid = gm if k in ("odd", "G", "d2odd") else gx
        plan.k[k] = _calibrate(k, e, mpf_of[k], taylors[k], grid)
    # edge forms: y = end - x
    Y = sp.Symbol("y", positive=True)
    for end, names in ((hi, ("f", "D", "d2f")), (m, ("odd", "G", "d2odd"))):
        if not math.isfinite(end):
            continue
        e_end = sp.nsimplify(end)
        ygrid = np.logspace(-12, np.log10(end / 2), 60)
        for k in names:
            ee = exprs[k].subs(X, e_end - Y).subs(Y, X)
            plan.k[k + "_e"] = _calibrate(k + "_e", ee, sp.lambdify(X, ee, modules="mpmath"), None, ygrid)
    _build_tables(plan)
    if want_closed != "none":
        _build_closed(plan, symbolic=want_closed == "symbolic")
    return plan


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
            ys = np.logspace(-40, np.log10(plan.hi / 2), 20000)
            fy = k["f_e"](ys)
            plan.sigma_edge = float(k["f"](np.array([plan.hi / 2]))[0])
            plan.gamma_edge_table = _make_table(ys, fy)
        if math.isfinite(plan.m):
            zs = np.logspace(-40, np.log10(plan.m / 2), 20000)
            plan.dk_edge = float(k["G"](np.array([plan.m / 2]))[0])
            plan.x_edge_table = _make_table(zs, k["G_e"](zs))
            gz = k["G_e"](np.logspace(-160, np.log10(plan.m / 2), 3000))   # bounded k_nl?
            top_g = gz[np.isfinite(gz)]
            if top_g.size and not np.any(np.isinf(gz)):
                plan.dk_max = float(np.max(top_g))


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


def _my_closed_form(law: Law) -> dict[str, sp.Expr] | None:
    """A closed form of the chain by inverting single-occurrence expressions (cheap, no solve)."""
    fR = law.branch(+1)
    odd = _odd_plus(law)
    gamma = _invert_tree(fR, SIGMA)
    if gamma is None:
        return None
    k_lin = sp.simplify(sp.diff(fR, X).subs(X, gamma))
    dodd = sp.diff(odd, X)
    if sp.count_ops(dodd) > 40:
        return None
    forms = [dodd, sp.simplify(dodd.rewrite(sp.cosh))]
    for form in forms:
        x_eff = _invert_tree(form, k_lin)
        if x_eff is not None:
            break
    else:
        return None
    oddf = sp.simplify(odd.rewrite(sp.sinh)) if odd.has(sp.exp) else odd
    feff = sp.simplify(oddf.subs(X, x_eff))
    return {"feff": feff, "k_lin": k_lin, "x_eff": sp.simplify(x_eff)}


def _build_closed(plan: Plan, symbolic: bool = False) -> None:
    """Closed forms (ours, then the symbolic module's), each trusted where it was checked."""
    law = plan.law
    cands: list[tuple[str, dict]] = []
    try:
        mine = _my_closed_form(law)
        if mine:
            cands.append(("tree inversion", mine))
    except Exception as exc:  # sympy failing on an exotic law is not an error of the law
        plan.notes.append(f"closed form (tree inversion) failed: {exc}")
    if symbolic:
        try:
            from . import symbolic
            chain = getattr(symbolic, "closed_chain", None) or getattr(symbolic, "closed_form")
            cf = chain(law, seconds=8.0)
            if cf is not None and not isinstance(cf, sp.Basic) and cf.feff is not None and cf.k_lin is not None and cf.x_eff is not None:
                cands.append(("nsim_theory.symbolic.closed_form",
                              {"feff": cf.feff, "k_lin": cf.k_lin, "x_eff": cf.x_eff}))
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
        f_, k_, x_, st, _, e_ = _root(plan, sg, True)
    keep = (st == OK) & (e_ < 1e-12)
    if keep.sum() < 5:
        return
    sg = sg[keep]
    ref = np.stack([f_[keep], k_[keep], x_[keep]], axis=1)
    tol = 64 * EPS + 2 * e_[keep]
    for source, exprs in cands:
        fns = {}
        try:
            for name, e in exprs.items():
                e2 = _stable_rewrite(e).subs(SIGMA, X)
                fns[name] = _lambdify(e2)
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
        plan.closed_source = {k: str(v) for k, v in exprs.items()} | {"source": source}
        plan.closed_trust = (lo_t, hi_t)
        plan.closed_error = _closed_error_vs_mpmath(plan, fns, lo_t, hi_t)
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
                     None if est is None else est.reshape(shape), law.name, method, _ratio_at_zero(plan.series))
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
        use_series = rest & (s <= plan.trusted_series_radius())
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
        tail = nz[-2:]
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
        x0 = np.exp(plan.x_table(ldk[i])).astype(s.dtype)
        if math.isfinite(plan.m):
            x0 = np.minimum(x0, plan.m * 0.75)
        x, conv, e = _newton(k["G"], k["d2odd"], dk[i], x0, 0.0, plan.m if math.isfinite(plan.m) else math.inf)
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


def _propagate(plan, s, var, dk, d2, xvar, F, dG, err_g, err_x, edge, xe, eps):
    """First-order propagation of kernel and solver errors through the four maps."""
    k = plan.k
    s, var, dk, xvar, F = (np.asarray(a, dtype=_WIDE) for a in (s, var, dk, xvar, F))
    with np.errstate(all="ignore"):
        kl = plan.k0 + dk
        kf = np.where(edge, k.get("f_e", k["f"]).error, k["f"].error)
        kd = np.where(edge, k.get("D_e", k["D"]).error, k["D"].error)
        rel_var = err_g + (kf + 2 * eps) * s / (kl * var)
        rel_dk = kd + np.abs(d2 * var / dk) * rel_var
        kg = np.where(xe, k.get("G_e", k["G"]).error, k["G"].error)
        ko = np.where(xe, k.get("odd_e", k["odd"]).error, k["odd"].error)
        rel_x = err_x + np.abs(dk / (dG * xvar)) * (rel_dk + kg + 2 * eps)
        slope = plan.k0 + dk   # f~'(x_eff) = k_lin
        est = ko + 2 * eps + np.abs(slope * xvar / F) * rel_x
    return np.where(np.isfinite(est), est, np.inf).astype(float)
