"""What :func:`~nsim_theory.numeric.evaluate` prepares once per law (cached): kernels,
the weak series' inputs, Newton tables and the closed form."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any, Callable

import mpmath
import numpy as np

from ..domain import one_sided
from ..existence import knl_profile
from ..laws import Law, X, as_law
from .calibration import _calibrate
from .closed import _build_closed, _closed_error_vs_mpmath
from .kernels import _edge_exprs, _edge_kernel_forms, _Kernel, _kernel_exprs, _kernel_forms, _side_exprs
from .series import WeakSeries, _leading_ratio, _ratio_at_zero, _series_bound, _taylor_of, _weak_series
from .tables import _build_tables, _Lazy, _Table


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
    series_reach: float = math.inf   # the series route serves no stress above this (0: a Piecewise switch)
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
        return min(self.series.radius, self.series_reach) if self.series is not None else 0.0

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


def _build_plan(law: Law, want_closed: str) -> Plan:
    from ..laws import _is_zero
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
    # sup (k_nl - k0) from the profile's limit at the end, not from float64 samples of the edge
    # kernel: those stay finite down to y = 1e-160 for x/sqrt(2 - x**2) (k_nl ~ y**-1.5), and
    # sigma = 1e100 was flagged BEYOND_KNL ("k_lin beyond sup f~'") although sup f~' = inf
    plan.dk_max = max(max(p.d_a, p.d_b) for p in profile.pieces)
    kR, kL, reach_r, reach_l = _side_exprs(law)
    branches = math.isinf(reach_r)      # the kernels are the branches at 0 (else the whole Piecewise)
    if not branches:
        plan.notes.append(f"a Piecewise piece switches at x = {min(reach_r, reach_l):.6g}: kernels of the "
                          "whole f, Taylor blends only below it, no weak-series route")
    exprs = _kernel_exprs(kR, kL, law._k0_symbolic)
    params, floats, exact = law._symbols, law._floats, law._exact
    forms = {k: _kernel_forms(e, params) for k, e in exprs.items()}
    NT = 28
    # Taylor coefficients at 0: of the branches there (x*Abs(x): x**2 right, -x**2 left)
    fR_t, fL_t = (one_sided(law._branch_symbolic(s), s, law._values) for s in (+1, -1))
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
        plan.k[k] = kernel = _calibrate(k, kf, floats, exact, taylors[k], gm if odd else gx)
        kernel.switch = min(kernel.switch, min(reach_r, reach_l) if odd else reach_r)   # the branches' reach
    # edge forms: y = end - x
    for end, names in ((hi, ("f", "D", "d2f")), (m, ("odd", "G", "d2odd"))):
        if not math.isfinite(end):
            continue
        eexprs, eparams, efloats, eexact = _edge_exprs(law, exprs, names, end)
        ygrid = np.logspace(-12, np.log10(end / 2), 60)
        for k, ee in eexprs.items():
            kf = _edge_kernel_forms(ee, eparams)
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
