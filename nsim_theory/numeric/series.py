"""The weak regime near sigma = 0: Taylor coefficients of the law at 0, the Puiseux series
of the chain built from them (mpmath series algebra), its radius, and the evaluation of its
sums that the ``series`` route of :mod:`.evaluator` runs."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable

import mpmath
import numpy as np
import sympy as sp

from ..calculus import classical_diff
from ..forms import bind_mpmath, bounded, mp_value
from ..laws import Law, X
from ..shape_cache import EXPR, STR, cached_step, list_of, optional, tuple_of
from .codes import EPS
from .horner import horner

__all__ = ["taylor_of", "WeakSeries", "weak_series", "leading_ratio", "series_bound", "eval_tau_series",
           "clear_shape_caches"]

# ---------------------------------------------------------------------------- Taylor coefficients at 0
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
            # factor_terms keeps (1 + x)^(n - k) n (n - 1)... from swelling; classical_diff drops the
            # DiracDelta(c) of Abs(x - c) with c a parameter (0 at x = 0: the kink is elsewhere)
            d = sp.factor_terms(classical_diff(d))
        if any(c.has(sp.nan, sp.zoo, sp.oo, -sp.oo) for c in coeffs):
            raise ValueError("not analytic at 0")
        return coeffs

    def compute():
        got = bounded(derive, seconds=3.0, what="Taylor coefficients (symbolic)")
        return (got.value, got.note), got.ok
    shape = tuple_of(optional(list_of(EXPR, min_len=n, max_len=n)), STR)
    coeffs, note = cached_step("taylor", (expr, params, n), compute, shape)
    if coeffs is None:
        return None, note
    return sp.lambdify(params, coeffs, modules="mpmath", dummify=True), note


def taylor_of(expr: sp.Expr, law: Law, n: int) -> list | None:
    """Taylor coefficients at 0 of a branch of the law (40 digits): from its shape's symbolic
    program, else by mpmath's numerical differentiation."""
    view = law.numeric_view
    program, _ = _taylor_program(expr, view.symbols, n)
    if program is not None:
        with mpmath.workdps(40):
            try:
                c = [mpmath.mpmathify(v) for v in program(*[mp_value(v) for v in view.exact])]
            except (ZeroDivisionError, ValueError, TypeError, OverflowError):
                return None
            return c if all(isinstance(v, mpmath.mpf) and mpmath.isfinite(v) for v in c) else None
    fn = bind_mpmath(sp.lambdify((X, *view.symbols), expr, modules="mpmath", dummify=True), view.exact)
    return _taylor(fn, n - 1)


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


def _below_noise(c: list, lead: int) -> bool:
    """Whether c has a nonzero term before its leading one (one :func:`_lead` took for noise)."""
    return any(c[j] != 0 for j in range(1, lead))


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

    @property
    def ratio_at_zero(self) -> float:
        """lim F_eff/sigma at 0 from F_eff ~ c sigma^p: inf (p < 1), c (p = 1), 0 (p > 1)."""
        if self.leading_power < 1:
            return math.inf
        return float(self.leading_coefficient) if self.leading_power == 1 else 0.0

    def terms(self, order: int | None = None) -> np.ndarray:
        """Coefficients truncated to tau^order."""
        c = self.feff.copy()
        if order is not None:
            c[order + 1:] = 0
        return c


def weak_series(aR: list, aL: list, k0, M: int) -> WeakSeries | None:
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
    if _below_noise(g, p) or _below_noise(d, ell0):
        # a lower term too small to tell from rounding (a2 = 1e-38 beside a3 = 0.25) is real
        # for an exact coefficient, and it is the one that leads as sigma -> 0: a series that
        # left it out would be wrong by orders of magnitude there, so none is built (root route)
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


def leading_ratio(aR: list, aL: list, k0, M: int) -> float | None:
    """lim F_eff/sigma at sigma -> 0 (as :attr:`WeakSeries.ratio_at_zero` of :func:`weak_series`) from
    the leading Taylor terms alone, without the series algebra: F_eff ~ k0 x_eff with
    g_p x_eff^p ~ d_l (sigma/k0)^l. None where only the series can tell (rounding noise
    below the leading term of f' - k0)."""
    with mpmath.workdps(40):
        n = len(aR)
        o1 = (aR[1] + aL[1]) / 2
        tiny = mpmath.mpf(10) ** (-mpmath.mp.dps + 8) * k0        # as _lead
        g, d = [mpmath.mpf(0)], [mpmath.mpf(0)]
        for i in range(1, n - 1):       # the coefficients up to both leading ones (not all 30)
            g.append((i + 1) * (aR[i + 1] - (-1) ** (i + 1) * aL[i + 1]) / 2)
            d.append((i + 1) * aR[i + 1])
            if any(abs(v) > tiny for v in g[1:]) and any(abs(v) > tiny for v in d[1:]):
                break
        p = _lead(g, 1, k0)
        ell = _lead(d, 1, k0)
        if p is None or g[p] <= 0 or ell is None or len(aR) < ell + M // p + 3:
            return math.inf                   # weak_series gives no series: no finite limit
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


def series_bound(aR: list, aL: list, k0: float, M: int) -> float:
    """An upper bound (with a factor 4 to spare) of the weak series' radius, in float64.

    The series of :func:`weak_series` done in float64 numpy (cheap, unlike the 40-digit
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
    # the whole chain, as weak_series: dk -> w = (dk / g_p)^(1/p) -> x_eff -> F_eff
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


# ---------------------------------------------------------------------------- evaluation
def eval_tau_series(c: np.ndarray, p: int, sigma: np.ndarray) -> np.ndarray:
    """sum_j c_j sigma^(j/p), using Horner in sigma when only one residue class occurs."""
    nz = np.flatnonzero(c)
    if nz.size == 0:
        return np.zeros_like(sigma)
    j0 = int(nz[0])
    if np.all((nz - j0) % p == 0):
        sub = c[j0::p]
        base = horner(sub, sigma)
        if j0 == 0:
            return base
        return base * (np.sqrt(sigma) if 2 * j0 == p else sigma ** (j0 / p))
    tau = np.sqrt(sigma) if p == 2 else sigma ** (1.0 / p)
    return horner(c, tau)


def clear_shape_caches() -> None:
    """Forget this module's per-shape cache (the Taylor programs): a cold start, for benchmarks."""
    _taylor_program.cache_clear()
