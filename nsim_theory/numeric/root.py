"""The ``root`` route (and ``edge``, ``extended``): the chain map by map, each inversion by
:mod:`.newton`, in the distance to a finite domain end where x itself cannot be resolved, in
long double where float64 overflows; and the first-order error estimate of the result."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .codes import (BEYOND_KNL, EDGE, EXTENDED, IN_JUMP, NONE, NOT_CONVERGED, NOT_INVERTIBLE, OK, OVERFLOW, ROOT,
                    SOFTENED)
from .newton import newton_solve

if TYPE_CHECKING:
    from .plan import Plan

__all__ = ["root_route"]

_WIDE = np.longdouble        # condition numbers of the error estimate (range, not digits)


def root_route(plan: Plan, s: np.ndarray, want_est: bool, dtype=float):
    """The map-by-map route for stresses s (all valid, > 0); long double retry on overflow."""
    out = _root_typed(plan, s.astype(dtype), want_est)
    f_, k_, x_, st, r_, e_ = out[:6]
    # float64 range trouble (a value or a derivative overflowing) or a stall: retry wider
    over = (((st == OK) & ~(np.isfinite(f_) & np.isfinite(k_) & np.isfinite(x_) & (out[6] <= 1e-13)))
            | (st == NOT_CONVERGED) | (st == OVERFLOW))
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


def _start(table, lt: np.ndarray, fallback: np.ndarray, end: float, edge: bool, dtype) -> np.ndarray:
    """Newton's starting points from a log-log table (``fallback`` where there is none), kept
    inside the bracket: below end/2 in the distance to the end, below 3/4 of a finite end."""
    v0 = (np.exp(table(lt)) if table is not None else fallback).astype(dtype)
    v0 = np.where(np.isfinite(v0), v0, fallback.astype(dtype))     # a lazy table that has no samples
    if edge:
        return np.minimum(v0, end / 2)
    return np.minimum(v0, 0.75 * end) if math.isfinite(end) else v0


def _invert(fun, slope, target, v0, end: float, edge: bool):
    """fun(x) = target for x in (0, end), fun increasing with derivative ``slope``; or near a
    finite end (``edge``) in the distance v = end - x, where fun and slope are the edge kernels
    (fun decreasing in v) and -fun(v) = -target is solved. Returns (v, converged, error)."""
    if edge:
        return newton_solve(lambda v: -fun(v), slope, -target, v0, 0.0, end)
    return newton_solve(fun, slope, target, v0, 0.0, end)


def _inverse_map(plan: Plan, sel, edge, target, lt, tables, fallback, end: float, fun: str, slope, then: str,
                 curvature: str, want_est: bool, solve=None):
    """One inversion of the chain at the points ``sel``: kernel ``fun`` = target, in x or, where
    ``edge``, in v = end - x with the edge kernels (name + "_e"). ``slope(suffix)`` gives the
    derivative; ``solve(target, start)`` replaces the plain solve away from the edge (k_nl on
    monotone pieces). Returns x, the variable solved in, its error, the converged mask, and the
    kernels ``then`` (the next map's input) and ``curvature`` (for the error estimate) there."""
    k = plan.k
    n = target.size
    x, var = np.full_like(target, np.nan), np.ones_like(target)
    err, conv = np.zeros(n), np.ones(n, bool)
    nxt = np.full_like(target, np.nan)
    curv = np.empty(n, _WIDE) if want_est else None
    for at_edge, part in ((False, sel & ~edge), (True, sel & edge)):
        if not part.any():
            continue
        i = np.flatnonzero(part)
        e_ = "_e" if at_edge else ""
        v0 = _start(tables[at_edge], lt[i], fallback[i], end, at_edge, target.dtype)
        if solve is not None and not at_edge:
            v, c, e = solve(target[i], v0)
        else:
            v, c, e = _invert(k[fun + e_], slope(e_), target[i], v0, end, at_edge)
        x[i] = end - v if at_edge else v
        var[i], err[i], conv[i] = v, e, c
        nxt[i] = k[then + e_](v)
        if want_est:
            curv[i] = k[curvature + e_](v.astype(_WIDE))
    return x, var, err, conv, nxt, curv


def _root_typed(plan: Plan, s: np.ndarray, want_est: bool):
    n = s.size
    eps = float(np.finfo(s.dtype).eps)
    status = np.zeros(n, np.int8)
    route = np.full(n, ROOT, np.int8)
    everywhere = np.ones(n, bool)
    # --- gamma = f^-1(sigma), in gamma or near a finite end in y = hi - gamma; then Delta k = f' - k0
    edge = s > plan.sigma_edge
    gamma, gvar, err_g, conv, dk, d2 = _inverse_map(
        plan, everywhere, edge, s, np.log(s), (plan.gamma_table, plan.gamma_edge_table), s / plan.k0, plan.hi,
        "f", lambda e_: lambda v, D=plan.k["D" + e_]: plan.k0 + D(v), "D", "d2f", want_est)
    status[~conv] = NOT_CONVERGED
    status[_below_range(~conv, edge, gvar)] = OVERFLOW
    k_lin = plan.k0 + dk
    # k_lin - k0 below the normal range of this dtype (f' - k0 ~ gamma^8 at tiny stress):
    # not a softened spring, an unresolved one; root_route retries it in long double
    # (a gap of exactly 0 at a gamma no power gamma^ell with ell < 16 underflows is a linear piece)
    under = (status == OK) & (dk >= 0) & (dk < np.finfo(s.dtype).tiny) & ((dk > 0) | (gamma < 1e-20))
    status[under] = NOT_CONVERGED
    soft = (status == OK) & ~(dk > 0)
    status[soft] = SOFTENED
    beyond = (status == OK) & np.isfinite(dk) & (dk >= plan.dk_max)   # inf: overflow, retried
    status[beyond] = BEYOND_KNL
    # --- x_eff = (f~')^-1(k_lin): f~'(x) - k0 = Delta k, in x_eff or in z = m - x_eff; then F_eff = f~(x_eff)
    good = status == OK
    ok_edge = good & (dk > plan.dk_edge)
    if plan.profile is not None:    # k_nl not monotonic: the edge route only on a last piece rising to the end
        last = plan.profile.pieces[-1]
        at_last = plan.profile.index(dk) == len(plan.profile.pieces) - 1
        ok_edge &= at_last if (last.rising and last.b >= plan.m) else False
    pieces = None if plan.profile is None else (lambda t, x0: _solve_on_pieces(plan, t, x0, plan.k0 + t))
    # no table where f~' - k0 is never positive on the sampled range (k_nl flat, then falling): start at 1
    x_eff, xvar, err_x, conv, feff, dG = _inverse_map(
        plan, good, ok_edge, dk, np.log(np.where(good, dk, 1.0)), (plan.x_table, plan.x_edge_table), np.ones(n),
        plan.m, "G", lambda e_: plan.k["d2odd" + e_], "odd", "d2odd", want_est, pieces)
    status[good & (x_eff == -2)] = NOT_INVERTIBLE     # _solve_on_pieces: no unique preimage, or none
    status[good & (x_eff == -1)] = BEYOND_KNL
    status[good & (x_eff == -3)] = IN_JUMP
    status[good & (x_eff < 0) & (status == OK)] = NOT_CONVERGED
    status[good & ~conv] = NOT_CONVERGED
    status[_below_range(good & ~conv, ok_edge, xvar)] = OVERFLOW
    route[(edge | ok_edge) & (status == OK)] = EDGE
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


def _below_range(failed: np.ndarray, edge: np.ndarray, var: np.ndarray) -> np.ndarray:
    """Failed edge inversions whose bracket closed on the smallest number of the dtype: the
    distance to the end is below its range (atanh(x/2) at sigma = 1e10: y = 4 exp(-2e10)),
    an overflow of the chain, not a solver that failed."""
    return failed & edge & (var <= 16 * np.finfo(var.dtype).smallest_subnormal)


def _solve_on_pieces(plan: Plan, dk: np.ndarray, x0: np.ndarray, k_lin: np.ndarray):
    """(f~')^-1 where k_nl is not monotonic: each stiffness on the one piece holding it.

    Returns (x, converged, error) with x = -2 where the preimage is not unique, -1 where
    there is none, -3 where there is none because k_lin is inside a jump (the caller flags them)."""
    G, dG = plan.k["G"], plan.k["d2odd"]
    which = plan.profile.index(dk)
    x = np.where(which < 0, which, -1).astype(dk.dtype)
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
            xs, cs, es = newton_solve(G, dG, dk[sel], start, a, b)
        else:
            xs, cs, es = newton_solve(lambda x: -G(x), lambda x: -dG(x), -dk[sel], start, a, b)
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
