"""The entry point :func:`evaluate`: per point, the route (zero, closed, series, root), in blocks;
the ``closed`` and ``series`` routes themselves (the ``root`` route is :mod:`.root`)."""

from __future__ import annotations

from typing import Any

import numpy as np
import sympy as sp

from ..errors import NotInvertibleError
from ..laws import Law, as_law
from .codes import (BEYOND_KNL, BEYOND_RANGE, CLOSED, EPS, IN_JUMP, LOW_ACCURACY, METHODS, NEGATIVE, NONE,
                    NOT_A_NUMBER, NOT_INVERTIBLE, OK, OVERFLOW, SERIES, STATUS_ERRORS, STATUS_MESSAGES, TARGET_RTOL,
                    ZERO)
from .horner import horner
from .plan import Plan
from .preparation import prepare
from .result import FeffArrays
from .root import root_route
from .series import eval_tau_series

__all__ = ["evaluate", "clear_string_laws"]

_CHUNK = 16384               # points per block (keeps the working set in cache)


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


_STRING_LAWS: dict[str, Law] = {}


def clear_string_laws() -> None:
    """Forget the laws built from catalog names and expression strings."""
    _STRING_LAWS.clear()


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
    raise STATUS_ERRORS[code](f"{law.name}: sigma = {s:.6g} (index {i}): {STATUS_MESSAGES[code]}{more}")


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
    if plan.sigma_max == np.inf:     # sigma = inf (1e400 read as a float) is not beyond sup f = inf
        status[s == np.inf] = OVERFLOW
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
        _closed_route(plan, s, feff, k_lin, x_eff, route, est)
    elif use_closed.any():
        _scatter(plan, _closed_route, s, use_closed, feff, k_lin, x_eff, route, est)
    if use_series.any():
        _scatter(plan, _series_route, s, use_series, feff, k_lin, x_eff, route, est)
    if use_root.any():
        idx = np.flatnonzero(use_root)
        out = root_route(plan, s[idx], est is not None)
        f_, k_, x_, st_, r_, e_ = out
        feff[idx], k_lin[idx], x_eff[idx], status[idx], route[idx] = f_, k_, x_, st_, r_
        if est is not None:
            est[idx] = e_
    if plan.profile is not None:        # k_nl not monotonic: the preimage of k_lin must be unique
        which = plan.profile.index(k_lin - plan.k0)
        amb = (status == OK) & ~zero & (which < 0)
        status[amb & (which == -2)] = NOT_INVERTIBLE
        status[amb & (which == -1)] = BEYOND_KNL
        status[amb & (which == -3)] = IN_JUMP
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


def _closed_route(plan: Plan, s, feff, k_lin, x_eff, route, est) -> None:
    c = plan.closed
    feff[:] = c["feff"](s)
    k_lin[:] = c["k_lin"](s)
    x_eff[:] = c["x_eff"](s)
    route.fill(CLOSED)
    if est is not None:
        lo_t, hi_t = plan.closed_trust
        inside = (s >= lo_t) & (s <= hi_t)
        est[:] = np.where(inside, 4 * plan.closed_error, np.inf)


def _series_route(plan: Plan, s, feff, k_lin, x_eff, route, est) -> None:
    ws = plan.series
    feff[:] = eval_tau_series(ws.feff, ws.p, s)
    x_eff[:] = eval_tau_series(ws.x_eff, ws.p, s)
    k_lin[:] = plan.k0 + horner(ws.dk, s)
    route.fill(SERIES)
    if est is not None:
        nz = np.flatnonzero(ws.feff)
        tail = nz[1:][-2:]      # the last two terms after the leading one (none: the series terminates)
        tau = s ** (1.0 / ws.p)
        trunc = sum(np.abs(ws.feff[j]) * tau ** j for j in tail)
        est[:] = trunc / np.abs(feff) + 8 * EPS
