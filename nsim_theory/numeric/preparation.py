"""Preparing a law for the float64 evaluator, once per law (cached): its kernels, each chosen
among equal forms and calibrated against mpmath, the inputs of its weak series, Newton's
starting tables and a closed form, gathered in a :class:`~.plan.Plan`."""

from __future__ import annotations

import math
import threading

import mpmath
import numpy as np

from ..domain import one_sided
from ..existence import knl_profile
from ..forms import is_zero
from ..laws import Law, X, as_law
from .calibration import calibrate
from .closed import build_closed
from .kernels import edge_exprs, edge_kernel_forms, kernel_exprs, kernel_forms, side_exprs
from .plan import Deferred, Plan
from .series import leading_ratio, series_bound, taylor_of, weak_series
from .tables import LazyTable, edge_table, make_table

__all__ = ["prepare", "build_plan", "clear_plans"]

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
    key = (law.numeric_view.key, closed_form)
    plan = _PLANS.get(key)
    if plan is None:
        with np.errstate(all="ignore"):
            plan = build_plan(law, closed_form)
        with _PLANS_LOCK:
            if len(_PLANS) > 256:
                _PLANS.clear()
            _PLANS[key] = plan
    return plan


def clear_plans() -> None:
    """Forget every prepared plan (the next :func:`prepare` of a law builds it again)."""
    _PLANS.clear()


def build_plan(law: Law, want_closed: str) -> Plan:
    """The plan of ``law``, built afresh (not cached; :func:`prepare` caches it)."""
    lo, hi = law.domain
    m = min(-lo, hi)
    k0 = law.k0
    invertible = _d2odd_nonzero_at(law, min(m / 2, 0.5)) or not (not law.d2odd.has(X) and is_zero(law.d2odd))
    plan = Plan(law, k0, hi, m, law.sigma_max, invertible)
    plan.notes.extend(law.notes)
    if not invertible:
        return plan
    profile = knl_profile(law)          # F_eff exists where k_lin has one preimage (FEFF_EXISTS)
    if profile.constant:                # linear odd part on the whole odd domain
        plan.invertible = False
        return plan
    plan.profile = None if profile.monotonic else profile
    # sup (k_nl - k0) from the profile's limit at the end, not from float64 samples of the edge
    # kernel: those stay finite down to y = 1e-160 for x/sqrt(2 - x**2) (k_nl ~ y**-1.5), which
    # would flag sigma = 1e100 BEYOND_KNL ("k_lin beyond sup f~'") although sup f~' = inf
    plan.dk_max = max(max(p.d_a, p.d_b) for p in profile.pieces)
    kR, kL, reach_r, reach_l = side_exprs(law)
    branches = math.isinf(reach_r)      # the kernels are the branches at 0 (else the whole Piecewise)
    if not branches:
        plan.notes.append(f"a Piecewise piece switches at x = {min(reach_r, reach_l):.6g}: kernels of the "
                          "whole f, Taylor blends only below it, no weak-series route")
    view = law.numeric_view
    exprs = kernel_exprs(kR, kL, view.k0)
    params, floats, exact = view.symbols, view.floats, view.exact
    forms = {k: kernel_forms(e, params) for k, e in exprs.items()}
    NT = 28
    # Taylor coefficients at 0: of the branches there (x*Abs(x): x**2 right, -x**2 left)
    fR_t, fL_t = (one_sided(view.branch(s), s, view.values) for s in (+1, -1))
    aR = taylor_of(fR_t, law, NT + 3)
    aL = taylor_of(fL_t, law, NT + 3) if fL_t != fR_t else aR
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
        plan.lazy_series = Deferred(_series_builder(aR, aL, k0))
        plan.leading_ratio = lambda: leading_ratio(aR, aL, k0, 22)
        plan.series_bound = series_bound(aR, aL, k0, 22)
        if not branches:   # the series of the branches at 0 gives the limit at 0, not a route beyond it
            plan.series_reach = 0.0
    # calibration grids: dense near 0, out to the edge of each variable's domain
    def grid_to(end):
        top = min(end, 1e3) if math.isfinite(end) else 1e3
        g = np.logspace(-14, np.log10(top), 150)
        return g[g < end]
    gx, gm = grid_to(hi), grid_to(m)
    for k, kf in forms.items():
        odd = k in ("odd", "G", "d2odd")
        plan.notes.extend(kf.notes)
        plan.k[k] = kernel = calibrate(k, kf, floats, exact, taylors[k], gm if odd else gx)
        kernel.switch = min(kernel.switch, min(reach_r, reach_l) if odd else reach_r)   # the branches' reach
    # edge forms: y = end - x
    for which, end, names in (("hi", hi, ("f", "D", "d2f")), ("odd", m, ("odd", "G", "d2odd"))):
        if not math.isfinite(end):
            continue
        eexprs, eparams, efloats, eexact = edge_exprs(law, exprs, names, end, which)
        ygrid = np.logspace(-12, np.log10(end / 2), 60)
        for k, ee in eexprs.items():
            kf = edge_kernel_forms(ee, eparams)
            plan.notes.extend(kf.notes)
            plan.k[k] = calibrate(k, kf, efloats, eexact, None, ygrid)
    _build_tables(plan)
    if want_closed != "none":
        build_closed(plan, symbolic=want_closed == "symbolic")
    return plan


def _series_builder(aR: list, aL: list, k0: float):
    """How the weak series is built from the Taylor coefficients of the branches (40 digits;
    None where the series algebra breaks down)."""
    def build():
        try:
            with mpmath.workdps(40):
                return weak_series(aR, aL, mpmath.mpf(k0), 22)
        except (ZeroDivisionError, ValueError):
            return None
    return build


def _d2odd_nonzero_at(law: Law, x: float) -> bool:
    """Whether f~''(x) is clearly nonzero at 30 digits (so f~ is not linear): one mpmath
    value instead of putting the parameter values into f~'' symbolically."""
    with mpmath.workdps(30):
        try:
            v = law.mp.d2odd(mpmath.mpf(x))
        except (ZeroDivisionError, ValueError, TypeError, OverflowError):
            return False
        return isinstance(v, mpmath.mpf) and mpmath.isfinite(v) and abs(v) > mpmath.mpf(10) ** -20


def _build_tables(plan: Plan) -> None:
    """Newton's starting tables of both inversions, in x and (built on first use) near a finite end."""
    k = plan.k
    top = plan.hi / 2 if math.isfinite(plan.hi) else 1e6
    xs = np.logspace(-9, np.log10(top), 20000) if top > 1e-9 else np.array([])
    with np.errstate(all="ignore"):
        plan.gamma_table = make_table(xs, k["f"](xs))
        mt = plan.m / 2 if math.isfinite(plan.m) else 1e6
        xm = np.logspace(-9, np.log10(mt), 20000)
        g = k["G"](xm)
        plan.x_table = make_table(xm, g)
        if math.isfinite(plan.hi):
            plan.sigma_edge = float(k["f"](np.array([plan.hi / 2]))[0])
            plan.gamma_edge_table = LazyTable(lambda: edge_table(k["f_e"], plan.hi))
        if math.isfinite(plan.m):
            plan.dk_edge = float(k["G"](np.array([plan.m / 2]))[0])
            plan.x_edge_table = LazyTable(lambda: edge_table(k["G_e"], plan.m))
