"""Where F_eff exists: one definition for every route (float64, exact, series, strategies).

The map (f~')^-1 of the NSIM chain (SI Eq. 16) needs a unique displacement with the
measured stiffness. The library's definition is :data:`FEFF_EXISTS`: k_nl = f~' need not
be monotonic, only the preimage of k_lin must be unique. A law whose k_nl first dips
below k0 and then rises (``Piecewise((x + x**3, x >= 0), (x/(1 - x), True))``) has F_eff
at every sigma > 0; one whose k_nl rises, falls and rises again has no F_eff where k_lin
falls in the overlap (the stiffness is reached at two or more displacements).

:func:`knl_profile` splits (0, m) into the monotone pieces of k_nl (from the sign changes
of f~'' on a logarithmic grid, each refined by bisection in mpmath), once per law; the
routes ask it which piece holds the preimage of a stiffness, or whether there is none
or more than one. A wiggle of k_nl narrower than the grid (40 points per decade from
1e-6 to 1e3, plus the approach to a finite end) is not seen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import mpmath
import numpy as np

from .errors import DomainError, NotInvertibleError
from .forms import abstract_numbers, mp_value

__all__ = ["FEFF_EXISTS", "Piece", "KnlProfile", "knl_profile"]

#: The definition every route implements (docs/numeric.md, the claims that depend on it).
FEFF_EXISTS = (
    "F_eff(sigma) exists where 0 <= sigma < sup f and, for sigma > 0, k_lin = f'(f^-1(sigma)) > k0 "
    "and the equation k_nl(x) = f~'(x) = k_lin has exactly one solution x_eff in (0, m) (m: the end "
    "of the odd domain); then F_eff = f~(x_eff). k_nl need not be monotonic (a dip below k0 is "
    "allowed); where k_lin is reached at two or more displacements F_eff does not exist "
    "(NotInvertibleError / status NOT_INVERTIBLE), as nowhere for a law whose odd part is linear.")


@dataclass(frozen=True)
class Piece:
    """k_nl monotone on (a, b): from k_a to k_b (the one-sided limits at the ends)."""

    a: float
    b: float
    k_a: float
    k_b: float
    d_a: float = 0.0      # k_a - k0 and k_b - k0, formed at 30 digits (stiffnesses just above k0
    d_b: float = 0.0      # are told apart by their excess over k0, not by k itself)

    @property
    def rising(self) -> bool:
        return self.k_b > self.k_a

    def holds(self, d) -> bool:
        """Whether the excess stiffness d = k - k0 is inside this piece's range."""
        lo, hi = sorted((self.d_a, self.d_b))
        return lo < d < hi


@dataclass(frozen=True)
class KnlProfile:
    """The monotone pieces of k_nl on (0, m), in order."""

    pieces: tuple[Piece, ...]

    @property
    def monotonic(self) -> bool:
        return len(self.pieces) == 1 and self.pieces[0].rising

    @property
    def constant(self) -> bool:
        """k_nl takes one value on all of (0, m) (the odd part is linear there): no F_eff anywhere."""
        return all(abs(p.d_b - p.d_a) <= 1e-13 * max(abs(p.k_a), 1e-300) for p in self.pieces)

    def count(self, d: float) -> int:
        """How many displacements x in (0, m) have k_nl(x) - k0 = d (at the profile's resolution)."""
        return sum(p.holds(d) for p in self.pieces)

    def piece_for(self, d, k_lin, *, what: str = "k_lin") -> Piece:
        """The one piece whose range holds the excess stiffness d = k_lin - k0 (> 0);
        DomainError (none) or NotInvertibleError (several)."""
        hits = [p for p in self.pieces if p.holds(d)]     # d as given (an mpf of 1e-600 stays > 0)
        if len(hits) == 1:
            return hits[0]
        if not hits:
            top = max(max(p.k_a, p.k_b) for p in self.pieces)
            raise DomainError(f"{what} = {float(k_lin):.8g} is beyond the range of k_nl (sup f~' = {top:.8g}): "
                              "no probe displacement reaches this stiffness")
        xs = ", ".join(f"({p.a:.4g}, {p.b:.4g})" for p in hits)
        raise NotInvertibleError(
            f"{what} = {float(k_lin):.8g} is reached by k_nl = f~' at {len(hits)} displacements (on {xs}), so "
            "(f~')^-1 is not unique and F_eff does not exist there")

    def index(self, d: np.ndarray) -> np.ndarray:
        """Per excess stiffness d = k_lin - k0 (> 0; a d that rounded to 0 counts as just above):
        the index of the one piece that holds it, -1 none, -2 several."""
        d = np.maximum(np.asarray(d, dtype=float), 5e-324)
        hits = np.zeros(d.shape, int)
        idx = np.full(d.shape, -1)
        for i, p in enumerate(self.pieces):
            lo, hi = sorted((p.d_a, p.d_b))
            inside = (d > lo) & (d < hi)
            hits += inside
            idx = np.where(inside, i, idx)
        return np.where(hits > 1, -2, idx)


def _sign_in_two_precisions(law, xs: np.ndarray, fast: np.ndarray) -> np.ndarray:
    """The sign of f~'' at xs (0: undecided, left to mpmath) where float64 and long double
    agree to 1e-6.

    The long double evaluation gets every input to 64 bits too: the parameters and the
    expression's own constants (1/3 as a long double, not the float64 that numpy code would
    print), so an agreement means neither the rounding of the inputs nor that of the
    arithmetic moved the float64 value by 1e-6 of itself, and its sign is the true one. What
    rounding could flip (cancellation, f~'' = 0, NaN, overflow) disagrees and is left to
    30-digit mpmath; so is everything where long double is no wider than float64.
    """
    out = np.zeros(xs.shape)
    if np.finfo(np.longdouble).eps >= np.finfo(float).eps:
        return out
    form = law._form
    shape, consts = _wide_form(form)
    try:
        fn = form.compiled(shape, "numpy", tuple(consts))
        args = [_wide(v) for v in (*law._exact, *consts.values())]
        wide = np.asarray(fn(xs.astype(np.longdouble), *args))
    except Exception:
        return out
    if wide.dtype != np.longdouble or wide.shape != xs.shape:   # computed in float64 after all
        return out
    ok = np.isfinite(fast) & np.isfinite(wide) & (fast != 0) & (np.abs(fast - wide) <= 1e-6 * np.abs(wide))
    return np.where(ok, np.sign(fast), 0.0)


@lru_cache(maxsize=256)
def _wide_form(form) -> tuple:
    """f~'' of a form with its non-integer constants as symbols (and their values)."""
    return abstract_numbers(form.d2odd)


def _wide(v) -> np.longdouble:
    """An exact sympy number as a long double (from 25 digits)."""
    with mpmath.workdps(25):
        return np.longdouble(mpmath.nstr(mp_value(v), 25, min_fixed=1, max_fixed=0))


@lru_cache(maxsize=256)
def knl_profile(law) -> KnlProfile:
    """The monotone pieces of k_nl = f~' of ``law`` on (0, m) (cached per law)."""
    m = law.odd_domain[1]
    xs = [x for x in (10.0 ** (e / 40) for e in range(-240, 121)) if x < m]
    if math.isfinite(m):
        xs += [m * (1 - 10.0 ** -e) for e in range(1, 10)]
        xs = sorted(set(xs))
    with np.errstate(all="ignore"):   # float64 first: where it overflows, mpmath would crawl
        try:
            fast = np.asarray(law.np.d2odd(np.array(xs)), dtype=float) * np.ones(len(xs))
        except Exception:
            fast = np.full(len(xs), np.nan)
        decided = np.where(np.isinf(fast), np.sign(fast), 0.0)
        decided = np.where(decided == 0, _sign_in_two_precisions(law, np.array(xs), fast), decided)
    fast_sign = dict(zip(xs, decided))
    with mpmath.workdps(30):
        d2 = law.mp.d2odd
        dk = law.mp.dodd

        def sign(x) -> int:
            if fast_sign.get(x, 0.0):
                return int(fast_sign[x])
            try:
                v = d2(mpmath.mpf(x))
            except (OverflowError, ValueError, ZeroDivisionError, TypeError):
                return 0      # not evaluable here (exp(exp(x)) at large x): no break recorded
            v = v.real if isinstance(v, mpmath.mpc) else mpmath.mpf(v)
            return 0 if v == 0 or not mpmath.isfinite(v) else (1 if v > 0 else -1)

        signs = [sign(x) for x in xs]
        breaks = []
        for (x0, s0), (x1, s1) in zip(zip(xs, signs), zip(xs[1:], signs[1:])):
            if s0 and s1 and s0 != s1:
                a, b = mpmath.mpf(x0), mpmath.mpf(x1)
                for _ in range(100):   # bisection to the extremum of k_nl
                    c = (a + b) / 2
                    if sign(c) == s0:
                        a = c
                    else:
                        b = c
                breaks.append((a + b) / 2)
        ends = [mpmath.mpf(0)] + breaks + [mpmath.mpf(m) if math.isfinite(m) else mpmath.inf]

        k0 = mp_value(law._k0)

        def k_at(x):
            """k_nl(x) - k0 at 30 digits (inf where k_nl is unbounded at the end)."""
            if x == 0:
                return mpmath.mpf(0)
            if mpmath.isinf(x) or (math.isfinite(m) and x >= m):
                # the limit at the end: unbounded if it keeps growing between two far points
                pts = ([mp_value(law._end_exact(m)) * (1 - mpmath.mpf(10) ** -e) for e in (20, 28)] if math.isfinite(m)
                       else [mpmath.mpf(10) ** 100, mpmath.mpf(10) ** 200])
                with np.errstate(all="ignore"):
                    try:
                        probe = np.asarray(law.np.dodd(np.array([float(t) for t in pts])), dtype=float)
                    except Exception:
                        probe = np.array([np.nan])
                if not np.all(np.isfinite(probe)):
                    return mpmath.inf      # beyond float64 there: unbounded for NSIM's purposes
                try:
                    v1, v2 = (dk(t) for t in pts)
                except (OverflowError, ValueError, ZeroDivisionError, TypeError):
                    return mpmath.inf      # too large to evaluate: unbounded for NSIM's purposes
                if not (mpmath.isfinite(v1) and mpmath.isfinite(v2)) or v2 > 1e300 or v2 > 2 * abs(v1) + 1e-6:
                    return mpmath.inf
                return v2 - k0
            return dk(x) - k0

        ds = [k_at(x) for x in ends]
        ks = [float(k0 + d) if mpmath.isfinite(d) else math.inf for d in ds]
        ds = [float(d) if mpmath.isfinite(d) else math.inf for d in ds]
    pieces = tuple(Piece(float(a), float(b) if mpmath.isfinite(b) else math.inf, ka, kb, da, db)
                   for a, b, ka, kb, da, db in zip(ends, ends[1:], ks, ks[1:], ds, ds[1:]))
    return KnlProfile(pieces)
