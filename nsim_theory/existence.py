"""Where F_eff exists: one definition for every route (float64, exact, series, strategies).

The map (f~')^-1 of the NSIM chain (SI Eq. 16) needs a unique displacement with the
measured stiffness. The library's definition is :data:`FEFF_EXISTS`: k_nl = f~' need not
be monotonic, nor continuous, only the preimage of k_lin must be unique. A law whose k_nl
first dips below k0 and then rises (``Piecewise((x + x**3, x >= 0), (x/(1 - x), True))``) has
F_eff at every sigma > 0; one whose k_nl rises, falls and rises again has no F_eff where
k_lin falls in the overlap (the stiffness is reached at two or more displacements); one
whose k_nl jumps at a kink of f (Piecewise, Min, Max, Abs, sign, Heaviside away from 0) has
no F_eff where k_lin falls inside the jump (no displacement has that stiffness).

:func:`knl_profile` splits (0, m) into the pieces on which k_nl is monotone and continuous:
at the kinks of the odd part (:mod:`nsim_theory.kinks`: the sign changes of the switch
functions, to 40 digits) and at the sign changes of f~'' on a logarithmic grid (each refined
by bisection in mpmath), once per law. Each piece carries the one-sided limits of k_nl at
its ends (at a kink: k_nl just left and just right of it, 1e-25 relative away, at 40 digits);
the routes ask it which piece holds the preimage of a stiffness, or whether there is none
(beyond sup f~', or inside a jump) or more than one. A wiggle of k_nl narrower than the grid
(40 points per decade from 1e-6 to 1e3, plus the approach to a finite end) is not seen.
The limit of k_nl at the end of the odd domain is taken from values near it, in mpmath
wherever float64 gives no number (a NaN is never read as a value).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import mpmath
import numpy as np

from .errors import ConvergenceError, DomainError, NotInvertibleError
from .forms import abstract_numbers, mp_value
from .kinks import odd_kinks

__all__ = ["FEFF_EXISTS", "Piece", "Jump", "KnlProfile", "knl_profile", "clear_shape_caches"]

#: The definition every route implements (docs/numeric.md, the claims that depend on it).
FEFF_EXISTS = (
    "F_eff(sigma) exists where 0 <= sigma < sup f and, for sigma > 0, k_lin = f'(f^-1(sigma)) > k0 "
    "and the equation k_nl(x) = f~'(x) = k_lin has exactly one solution x_eff in (0, m) (m: the end "
    "of the odd domain); then F_eff = f~(x_eff). k_nl need not be monotonic (a dip below k0 is "
    "allowed); where k_lin is reached at two or more displacements F_eff does not exist "
    "(NotInvertibleError / status NOT_INVERTIBLE), as nowhere for a law whose odd part is linear. "
    "k_nl need not be continuous either: at a kink of f (Piecewise, Min, Max, Abs, sign, Heaviside "
    "away from 0) f~ has no derivative and k_nl jumps between its one-sided limits; a k_lin strictly "
    "inside such a jump (or equal to one of its ends) has no solution there, and where it has none "
    "elsewhere F_eff does not exist (DomainError / status IN_JUMP): no probe displacement has that "
    "stiffness.")

_SIDE = 25            # one-sided values of k_nl at a kink x: at x (1 -+ 10^-_SIDE)
_DPS = 40


@dataclass(frozen=True)
class Piece:
    """k_nl monotone and continuous on (a, b): from k_a to k_b (the one-sided limits at the ends)."""

    a: float
    b: float
    k_a: float
    k_b: float
    d_a: float = 0.0      # k_a - k0 and k_b - k0, formed at 40 digits (stiffnesses just above k0
    d_b: float = 0.0      # are told apart by their excess over k0, not by k itself)
    kink_a: bool = False  # the end is a kink of f~ (k_nl may jump there): a precise mpmath end below
    kink_b: bool = False
    a_mp: mpmath.mpf | None = None     # the ends at 40 digits (None: the float is exact: 0, m, inf)
    b_mp: mpmath.mpf | None = None

    @property
    def rising(self) -> bool:
        return self.k_b > self.k_a

    def holds(self, d) -> bool:
        """Whether the excess stiffness d = k - k0 is inside this piece's range."""
        lo, hi = sorted((self.d_a, self.d_b))
        return lo < d < hi


@dataclass(frozen=True)
class Jump:
    """k_nl jumps at the kink x from k_left (its limit from below) to k_right (from above)."""

    x: float
    k_left: float
    k_right: float
    d_left: float
    d_right: float

    def holds(self, d) -> bool:
        lo, hi = sorted((self.d_left, self.d_right))
        return lo <= d <= hi


@dataclass(frozen=True)
class KnlProfile:
    """The monotone, continuous pieces of k_nl on (0, m), in order, and its jumps at kinks."""

    pieces: tuple[Piece, ...]
    jumps: tuple[Jump, ...] = ()

    @property
    def monotonic(self) -> bool:
        return len(self.pieces) == 1 and self.pieces[0].rising

    @property
    def constant(self) -> bool:
        """k_nl takes one value on all of (0, m) (the odd part is linear there): no F_eff anywhere."""
        ks = [abs(k) for p in self.pieces for k in (p.k_a, p.k_b)]
        ds = [abs(d) for p in self.pieces for d in (p.d_a, p.d_b)]
        return all(math.isfinite(k) for k in ks) and max(ds) <= 1e-13 * max(max(ks), 1e-300)

    def count(self, d: float) -> int:
        """How many displacements x in (0, m) have k_nl(x) - k0 = d (at the profile's resolution)."""
        return sum(p.holds(d) for p in self.pieces)

    def jump_for(self, d) -> Jump | None:
        """The jump whose gap holds the excess stiffness d, where no piece reaches d."""
        if any(p.holds(d) for p in self.pieces):
            return None
        return next((j for j in self.jumps if j.holds(d)), None)

    def piece_for(self, d, k_lin, *, what: str = "k_lin") -> Piece:
        """The one piece whose range holds the excess stiffness d = k_lin - k0 (> 0);
        DomainError (none: beyond sup f~', or inside a jump) or NotInvertibleError (several)."""
        hits = [p for p in self.pieces if p.holds(d)]     # d as given (an mpf of 1e-600 stays > 0)
        if len(hits) == 1:
            return hits[0]
        if not hits:
            jump = self.jump_for(d)
            if jump is not None:
                raise DomainError(
                    f"{what} = {float(k_lin):.8g} is inside the jump of k_nl = f~' at the kink x = {jump.x:.8g} "
                    f"(from {jump.k_left:.8g} to {jump.k_right:.8g}) and reached nowhere else: no probe "
                    "displacement has this stiffness, so F_eff does not exist there")
            top = max(max(p.k_a, p.k_b) for p in self.pieces)
            raise DomainError(f"{what} = {float(k_lin):.8g} is beyond the range of k_nl (sup f~' = {top:.8g}): "
                              "no probe displacement reaches this stiffness")
        xs = ", ".join(f"({p.a:.4g}, {p.b:.4g})" for p in hits)
        raise NotInvertibleError(
            f"{what} = {float(k_lin):.8g} is reached by k_nl = f~' at {len(hits)} displacements (on {xs}), so "
            "(f~')^-1 is not unique and F_eff does not exist there")

    def index(self, d: np.ndarray) -> np.ndarray:
        """Per excess stiffness d = k_lin - k0 (> 0; a d that rounded to 0 counts as just above):
        the index of the one piece that holds it, -1 none (beyond sup f~'), -2 several,
        -3 none because it is inside a jump of k_nl."""
        d = np.maximum(np.asarray(d, dtype=float), 5e-324)
        hits = np.zeros(d.shape, int)
        idx = np.full(d.shape, -1)
        for i, p in enumerate(self.pieces):
            lo, hi = sorted((p.d_a, p.d_b))
            inside = (d > lo) & (d < hi)
            hits += inside
            idx = np.where(inside, i, idx)
        gap = np.zeros(d.shape, bool)
        for j in self.jumps:
            lo, hi = sorted((j.d_left, j.d_right))
            gap |= (d >= lo) & (d <= hi)
        return np.where(hits > 1, -2, np.where((hits == 0) & gap, -3, idx))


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
    view = law.numeric_view
    form = view.form
    shape, consts = _wide_form(form)
    try:
        fn = form.compiled(shape, "numpy", tuple(consts))
        args = [_wide(v) for v in (*view.exact, *consts.values())]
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
    """The monotone, continuous pieces of k_nl = f~' of ``law`` on (0, m) (cached per law)."""
    m = law.odd_domain[1]
    ks = odd_kinks(law)
    kx = [float(k.x) for k in ks]
    xs = [x for x in (10.0 ** (e / 40) for e in range(-240, 121)) if x < m]
    if math.isfinite(m):
        xs += [m * (1 - 10.0 ** -e) for e in range(1, 10)]
    # grid points on a kink (x = 1 is one) would give k_nl at the kink itself: one side's value or the mean
    xs = sorted({x for x in xs if all(abs(x - c) > 1e-9 * c for c in kx)})
    with np.errstate(all="ignore"):   # float64 first: where it overflows, mpmath would crawl
        try:
            fast = np.asarray(law.np.d2odd(np.array(xs)), dtype=float) * np.ones(len(xs))
        except Exception:
            fast = np.full(len(xs), np.nan)
        decided = np.where(np.isinf(fast), np.sign(fast), 0.0)
        decided = np.where(decided == 0, _sign_in_two_precisions(law, np.array(xs), fast), decided)
    fast_sign = dict(zip(xs, decided))
    with mpmath.workdps(_DPS):
        d2, dk = law.mp.d2odd, law.mp.dodd
        k0 = mp_value(law.numeric_view.k0_exact)
        side = mpmath.mpf(10) ** -_SIDE

        def sign(x) -> int:
            if isinstance(x, float) and fast_sign.get(x, 0.0):
                return int(fast_sign[x])
            try:
                v = d2(mpmath.mpf(x))
            except (OverflowError, ValueError, ZeroDivisionError, TypeError):
                return 0      # not evaluable here (exp(exp(x)) at large x): no break recorded
            v = v.real if isinstance(v, mpmath.mpc) else mpmath.mpf(v)
            return 0 if v == 0 or not mpmath.isfinite(v) else (1 if v > 0 else -1)

        def excess(x) -> mpmath.mpf:
            """k_nl(x) - k0 at 40 digits (a typed error where it has no value)."""
            try:
                v = dk(mpmath.mpf(x))
            except (OverflowError, ValueError, ZeroDivisionError, TypeError) as exc:
                raise ConvergenceError(f"{law.name}: k_nl = f~' cannot be evaluated at x = {mpmath.nstr(x, 10)} "
                                       f"({exc}): where F_eff exists is unknown") from None
            v = v.real if isinstance(v, mpmath.mpc) else mpmath.mpf(v)
            if not mpmath.isfinite(v):
                raise ConvergenceError(f"{law.name}: k_nl = f~' is {v} at x = {mpmath.nstr(x, 10)}: "
                                       "where F_eff exists is unknown")
            return v - k0

        # the runs between kinks: (left end, right end, sample points), each end (x, is a kink)
        bounds = [(mpmath.mpf(0), False)] + [(k.x, True) for k in ks] + \
                 [(mpmath.mpf(m) if math.isfinite(m) else mpmath.inf, False)]
        raw: list[tuple] = []    # (a, b, d_a, d_b, kink_a, kink_b)
        for (L, kl), (R, kr) in zip(bounds, bounds[1:]):
            pts = ([L * (1 + side)] if kl else []) + [x for x in xs if L < x < R] + ([R * (1 - side)] if kr else [])
            signs = [sign(x) for x in pts]
            cuts = [L]
            for (x0, s0), (x1, s1) in zip(zip(pts, signs), zip(pts[1:], signs[1:])):
                if s0 and s1 and s0 != s1:
                    a, b = mpmath.mpf(x0), mpmath.mpf(x1)
                    for _ in range(110):   # bisection to the extremum of k_nl
                        c = (a + b) / 2
                        if sign(c) == s0:
                            a = c
                        else:
                            b = c
                    cuts.append((a + b) / 2)
            cuts.append(R)
            vals = ([excess(L * (1 + side)) if kl else mpmath.mpf(0)] + [excess(c) for c in cuts[1:-1]]
                    + [excess(R * (1 - side)) if kr else _limit_at_end(law, m, cuts[-2], dk, k0)])
            for i in range(len(cuts) - 1):
                raw.append((cuts[i], cuts[i + 1], vals[i], vals[i + 1], kl and i == 0, kr and i == len(cuts) - 2))
        pieces, jumps = _join(raw, k0)
    return KnlProfile(tuple(pieces), tuple(jumps))


def _join(raw: list[tuple], k0) -> tuple[list[Piece], list[Jump]]:
    """Pieces from the raw (a, b, d_a, d_b, kink_a, kink_b) runs: neighbours across a kink where
    k_nl does not jump and keeps its direction are one piece; a kink where it jumps is a Jump."""
    out: list[list] = []
    jumps: list[Jump] = []
    for a, b, da, db, ka, kb in raw:
        if out and ka:
            prev = out[-1]
            dl = prev[3]
            scale = max(abs(dl + k0), abs(da + k0), abs(k0))
            if abs(da - dl) > mpmath.mpf(10) ** -18 * scale:
                jumps.append(Jump(float(a), float(k0 + dl), float(k0 + da), _fd(dl), _fd(da)))
            elif (prev[3] - prev[2]) * (db - da) > 0:     # continuous and monotone in the same direction
                prev[1], prev[3], prev[5] = b, db, kb
                continue
        out.append([a, b, da, db, ka, kb])
    pieces = []
    for a, b, da, db, ka, kb in out:
        fin = lambda v: mpmath.isfinite(v)  # noqa: E731
        pieces.append(Piece(float(a), float(b) if fin(b) else math.inf,
                            float(k0 + da) if fin(da) else math.inf, float(k0 + db) if fin(db) else math.inf,
                            _fd(da), _fd(db), ka, kb, +a if ka else None, +b if kb else None))
    return pieces, jumps


def _fd(d) -> float:
    return float(d) if mpmath.isfinite(d) else math.inf


def _limit_at_end(law, m: float, last, dk, k0) -> mpmath.mpf:
    """lim k_nl - k0 at the end of the odd domain (inf where k_nl is unbounded there), from three
    points near it beyond the last cut. float64 first (an overflow upwards is an unbounded k_nl);
    where float64 gives NaN (0 * inf: Heaviside(x - exp(x)) * exp(x) at 1e100) the values are
    taken in mpmath, and where mpmath has none either the profile cannot be completed
    (ConvergenceError): a NaN is never read as a value."""
    if math.isfinite(m):
        end = mp_value(law.exact_end("odd"))    # m is the end of the odd domain
        pts = [end * (1 - mpmath.mpf(10) ** -e) for e in (20, 28, 36)]
    else:
        p1 = max(mpmath.mpf(10) ** 100, abs(last) * mpmath.mpf(10) ** 10)
        pts = [p1, p1 * mpmath.mpf(10) ** 50, p1 * mpmath.mpf(10) ** 100]
    with np.errstate(all="ignore"):
        try:
            probe = np.asarray(law.np.dodd(np.array([float(t) for t in pts])), dtype=float) * np.ones(3)
        except Exception:
            probe = np.full(3, np.nan)
    if probe[-1] == np.inf:
        return mpmath.inf          # beyond float64 there: unbounded for NSIM's purposes
    vals = []
    for t in pts:
        try:
            v = dk(t)
        except OverflowError:
            return mpmath.inf      # too large for mpmath's exponent: unbounded
        except (ValueError, ZeroDivisionError, TypeError) as exc:
            v = exc
        v = v.real if isinstance(v, mpmath.mpc) else v
        if not (isinstance(v, mpmath.mpf) and (mpmath.isfinite(v) or v == mpmath.inf)):
            raise ConvergenceError(f"{law.name}: the limit of k_nl = f~' towards x = {mpmath.nstr(pts[-1], 5)} "
                                   f"cannot be evaluated (float64 gives {probe[-1]}, mpmath {v}): where F_eff "
                                   "exists above the stiffnesses sampled is unknown")
        vals.append(v)
    k1, k2, k3 = vals
    # unbounded: still growing by steps that do not shrink (a power or a logarithm: k ~ log x
    # steps by the same amount each time); a limit L - c x^-p steps by 10^-50p less each time
    if k3 == mpmath.inf or k3 > 1e300 or (k3 - k2 > 1e-9 * abs(k3) and k3 - k2 >= (k2 - k1) / 2):
        return mpmath.inf
    return k3 - k0


def clear_shape_caches() -> None:
    """Forget this module's per-shape cache (f~'' with its constants as symbols): a cold start, for benchmarks."""
    _wide_form.cache_clear()
