"""The ``root`` route (and ``edge``, ``extended``): the chain map by map, each inversion by
:mod:`.newton`, in the distance to a finite domain end where x itself cannot be resolved, in
long double where float64 overflows; and the first-order error estimate of the result."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .codes import BEYOND_KNL, EDGE, EXTENDED, NONE, NOT_CONVERGED, NOT_INVERTIBLE, OK, ROOT, SOFTENED
from .newton import _newton

if TYPE_CHECKING:
    from .plan import Plan

_WIDE = np.longdouble        # condition numbers of the error estimate (range, not digits)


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
