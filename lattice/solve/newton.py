"""Newton-Krylov energy minimisation of spring networks (:func:`minimize`).

Strategy (each part answers a failure mode of a simpler scheme):

* Far from the solution the Newton matrix is the *PSD Hessian* (compressed springs'
  negative transverse stiffness dropped): always a descent direction.
* Once the residual is small (``switch_rtol``) or PSD steps converge only linearly (and from
  then on, never back to the PSD matrix), the *true Hessian* is used in a *trust-region*
  Newton method: Steihaug-CG (preconditioned by the AMG hierarchy of the PSD Hessian, the
  region measured in its norm) follows directions of negative curvature to the region's boundary, so a network
  that buckles and snaps through (linear springs keep their full compressive force) gets
  past the saddle instead of creeping along PSD directions; steps are accepted by the
  ratio of actual to predicted energy decrease. Quadratic convergence near the solution.
* Converged means the largest free-node force is below ``rtol`` of the largest tension
  *and* every node is in equilibrium against its own bonds' force scale (``local_rtol``).
* The PSD line search tests the energy (Armijo) while its decrease is resolvable in float64,
  and the gradient norm below that, where energy differences are rounding noise.
* Linear solves: CG preconditioned by a smoothed-aggregation AMG hierarchy of the PSD
  Hessian; its aggregates are kept across Newton steps (until CG slows down) and its coarse
  operators refreshed for each new matrix; inexact Newton forcing terms (Eisenstat-Walker)
  so early steps are cheap.
* A step that multiplies the largest bond tension by more than ``tension_growth`` is
  shortened: the linear model overshoots exponential springs.
* Where Newton stalls (the global energy change is float64 noise and the trust region
  shrinks to nothing), the nodes still out of balance are moved one at a time, each to a
  minimum of its own bonds' energy (exact 3x3 Hessian, scipy's trust-exact, which leaves a
  saddle), and Newton goes on: a node held by slack compressed bonds beside bonds at 1e6
  sits on a saddle the global step cannot see. At most three such rounds.

The steps themselves (trust region, line search, node relaxation) are in
:mod:`lattice.solve.steps`; :func:`lattice.solve.continuation` moves the boundary in load steps.
A run is a :class:`_Newton` state advanced one iteration at a time. Non-convergence is returned
as ``success=False`` with a status and message, never raised.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from nsim_theory.errors import DomainError

from .._lib.memory import peak_memory_mb
from ..network import Evaluation, SpringEnergy, local_residual_function, local_residuals_function
from .linalg import AMGPreconditioner, pcg
from .results import (CONVERGED, INVALID_START, IterationInfo, MAX_ITER, MinimizeResult, NO_STEP, STALLED,
                      STATUS_MESSAGES)
from .steps import (LineSearchFailed, RESOLVABLE_FACTOR, dot_flat, energy_noise, forcing_term, line_search,
                    relax_nodes, row_norm_max, trust_region_step)

__all__ = ["minimize"]

#: a residual below this fraction of the best one so far is progress
_PROGRESS = 0.999
#: iterations without progress, while the energy no longer tells it, before Newton has stalled
_STALL_ITERATIONS = 8
#: rounds of :func:`lattice.solve.steps.relax_nodes` one minimisation may try, and nodes per round
_ESCAPES, _ESCAPE_NODES = 3, 256
#: a PSD step that leaves more than this fraction of the residual is slow; after _SLOW_STEPS slow
#: steps in a row ``"auto"`` enters the trust-region phase
_SLOW_RATIO, _SLOW_STEPS = 0.5, 2

#: a kept AMG hierarchy is refreshed before the next solve once a solve needs more CG iterations
#: than this (-1: before every solve). On the PSD path a refresh before every solve costs less
#: than the CG iterations a hierarchy of an older matrix adds (the trust phase's growth rule,
#: below, refreshes too late there).
_REFRESH_AFTER_CG = -1

#: in the trust-region phase, refresh once a solve needs more than _TRUST_REFRESH_GROWTH times
#: (+ _TRUST_REFRESH_SLACK) the CG iterations of the first solve after the last refresh (0: the
#: rule of _REFRESH_AFTER_CG there too)
_TRUST_REFRESH_GROWTH = 2.0
_TRUST_REFRESH_SLACK = 4
#: how a CG solve ends that always asks for a refresh
_CG_FAILED = ("maxiter", "breakdown")

#: the AMG hierarchy is rebuilt once a solve needs more than max(_REBUILD_MIN_CG, _REBUILD_GROWTH
#: times the CG iterations of the first solve after its setup)
_REBUILD_MIN_CG, _REBUILD_GROWTH = 30, 3


def _check_inputs(energy: SpringEnergy, x0: np.ndarray, fixed, external) -> tuple[np.ndarray, np.ndarray]:
    n = energy.n_nodes
    x = np.array(x0, dtype=float, copy=True)
    if x.shape != (n, 3):
        raise DomainError(f"positions must have shape ({n}, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise DomainError("positions contain NaN or inf")
    fixed = np.zeros(n, dtype=bool) if fixed is None else np.asarray(fixed, dtype=bool)
    if fixed.shape != (n,):
        raise DomainError(f"fixed must be a boolean mask of length {n}, got shape {fixed.shape}")
    if fixed.all():
        raise DomainError("every node is fixed: nothing to minimise")
    if external is not None:
        external = np.asarray(external, dtype=float)
        if external.shape != (n, 3) or not np.all(np.isfinite(external)):
            raise DomainError(f"external forces must be a finite ({n}, 3) array")
    return x, fixed


def _unmet(res: float, tol: float, local: float, local_rtol: float) -> str:
    if res > tol:
        return f"residual {res:.3e} > tolerance {tol:.3e}"
    return f"max local residual {local:.3e} > {local_rtol:.1e}"


@dataclass(frozen=True)
class _Settings:
    """The options of :func:`minimize`, validated."""

    rtol: float
    atol: float
    max_iter: int
    hessian: str
    switch_rtol: float
    max_step: float
    cg_maxiter: int
    cg_maxiter_far: int
    callback: Callable[[IterationInfo], None] | None
    rigid_modes: bool
    max_extrapolation: float
    amg_refresh: bool | str
    on_growth: bool
    tension_growth: float
    local_rtol: float


@dataclass(frozen=True)
class _Step:
    """The step one iteration took (``kind``: ``"psd"`` or ``"true"``) and its CG solve."""

    kind: str
    alpha: float
    ev: Evaluation
    x: np.ndarray
    cg_iterations: int
    cg_status: str


@dataclass(eq=False)
class _Newton:
    """One run of :func:`minimize`: the problem, and the state that changes from one iteration to
    the next. :meth:`iterate` advances it by one Newton iteration; :meth:`finish` makes the result."""

    energy: SpringEnergy
    free: np.ndarray
    external: np.ndarray | None
    opt: _Settings
    x: np.ndarray
    # set up by __post_init__ and start
    t_start: float = field(init=False)
    tm: dict = field(init=False)                # wall seconds by part
    ev: Evaluation = field(init=False)
    floor: float = field(init=False)            # the force floor of the per-node test
    local_of: Callable = field(init=False)      # evaluation -> largest per-node residual
    pattern: object = field(init=False, default=None)
    points: np.ndarray | None = field(init=False, default=None)
    # the state
    prec: AMGPreconditioner | None = field(init=False, default=None)
    history: list = field(init=False, default_factory=list)
    counters: dict = field(init=False, default_factory=lambda: {
        "cg": 0, "amg": 0, "true": 0, "psd": 0, "refresh": 0, "relaxed": 0, "escapes": 0})
    rebuild: bool = field(init=False, default=False)            # set up a new hierarchy next
    cg_after_setup: int | None = field(init=False, default=None)
    gnorm_prev: float | None = field(init=False, default=None)
    eta_prev: float = field(init=False, default=0.5)
    slow: int = field(init=False, default=0)                    # slow PSD steps in a row
    best_res: float = field(init=False, default=np.inf)
    no_progress: int = field(init=False, default=0)
    refresh_due: bool = field(init=False, default=True)
    cg_after_refresh: int | None = field(init=False, default=None)
    last_true: bool = field(init=False, default=False)
    trust: bool = field(init=False, default=False)              # sticky: the trust-region phase (auto)
    radius: float = field(init=False, default=np.inf)           # trust radius; inf: Newton until a step fails
    resolvable: bool = field(init=False, default=True)          # the last step's energy change was above noise

    def __post_init__(self) -> None:
        self.t_start = time.perf_counter()
        self.tm = {"evaluate": 0.0, "hessian": 0.0, "amg_setup": 0.0, "amg_refresh": 0.0, "cg": 0.0}
        self.ev = self.evaluate(self.x)
        local_rtol, atol = self.opt.local_rtol, self.opt.atol
        self.floor = atol / local_rtol if 0 < local_rtol < np.inf else atol * 1e6
        self.local_of = local_residual_function(self.energy, self.free, self.floor)

    def evaluate(self, y: np.ndarray) -> Evaluation:
        t0 = time.perf_counter()
        ev = self.energy.evaluate(y, self.external)
        self.tm["evaluate"] += time.perf_counter() - t0
        return ev

    def start(self, preconditioner: AMGPreconditioner | None) -> None:
        """The Hessian's pattern, and the hierarchy handed in where it fits the free nodes."""
        self.pattern = self.energy.pattern(self.free)
        self.points = self.energy.network.positions[self.free]
        fits = preconditioner is not None and preconditioner.shape[0] == 3 * self.pattern.n_free
        self.prec = preconditioner if fits else None
        self.rebuild = self.prec is None
        self.refresh_due = not self.opt.on_growth     # a hierarchy handed in was built for another matrix

    # ------------------------------------------------------------------------- one iteration
    def iterate(self, it: int) -> MinimizeResult | None:
        """Iteration ``it``: the convergence and stall tests, the Newton matrix, the step and its
        acceptance. A result ends the run; None goes on with the next iteration, also where this
        one took no step (nodes relaxed, or the line search handed over to the trust region)."""
        o = self.opt
        g = self.ev.gradient[self.free]
        res = row_norm_max(g)
        fmax = self.ev.max_bond_force
        tol = max(o.rtol * fmax, o.atol)
        self.history.append(res)
        local = self.local_of(self.ev) if (res <= tol and o.local_rtol < np.inf) else 0.0
        if res <= tol and local <= o.local_rtol:
            return self.finish(CONVERGED, it)
        if it == o.max_iter:
            return self.finish(MAX_ITER, it, _unmet(res, tol, local, o.local_rtol))
        if res < _PROGRESS * self.best_res:
            self.best_res, self.no_progress = res, 0
        elif not self.resolvable or res <= tol:
            # the energy no longer tells progress (or only the local criterion is unmet)
            self.no_progress += 1
            if self.no_progress >= _STALL_ITERATIONS:
                if self.escape(tol):
                    return None
                return self.finish(STALLED, it, _unmet(res, tol, local, o.local_rtol))

        gflat = g.ravel()
        gnorm = float(np.sqrt(np.multiply(gflat, gflat).sum()))
        # --- which Hessian
        near = res <= o.switch_rtol * max(fmax, o.atol)
        # once in the true-Hessian phase, stay: PSD steps taken whenever the residual crosses
        # switch_rtol again undo the trust-region steps' progress, and the residual stalls there
        self.trust = self.trust or (o.hessian == "auto" and (self.slow >= _SLOW_STEPS or near))
        want_true = o.hessian == "true" or (o.hessian == "auto" and (near or self.trust))
        h, refreshed = self.newton_matrix(near, want_true)
        eta = forcing_term(gnorm, self.gnorm_prev, self.eta_prev, res, tol)
        # far from the solution a rough direction is enough: bound the CG work there
        budget = o.cg_maxiter if (near or self.trust) else min(o.cg_maxiter, o.cg_maxiter_far)
        if want_true:
            step = self.trust_step(it, h, gflat, gnorm, tol, eta, budget)
        else:
            step = self.psd_step(it, h, gflat, gnorm, eta, budget)
        if not isinstance(step, _Step):
            return step
        self.update_refresh_rule(step, refreshed, want_true)
        self.counters[step.kind] += 1
        self.update_rebuild_rule(step, near)
        self.advance(it, step, res, tol, gnorm, eta)
        return None

    def newton_matrix(self, near: bool, want_true: bool):
        """This iteration's Newton matrix (true or PSD Hessian), the preconditioner set up or
        refreshed for it; and whether the hierarchy was made for this matrix (set up or refreshed)."""
        o = self.opt
        t0 = time.perf_counter()
        h_psd = None
        refreshed = self.rebuild
        if not want_true or self.rebuild:
            h_psd = self.pattern.fill(self.energy.bond_blocks(self.x, psd=True))
        h = self.pattern.fill(self.energy.bond_blocks(self.x, psd=False)) if want_true else h_psd
        self.tm["hessian"] += time.perf_counter() - t0
        if self.rebuild:
            t0 = time.perf_counter()
            self.prec = AMGPreconditioner(h_psd, self.points if o.rigid_modes else None)
            self.tm["amg_setup"] += time.perf_counter() - t0
            self.counters["amg"] += 1
            self.rebuild = False
            self.cg_after_setup = None
        elif o.amg_refresh and hasattr(self.prec, "refresh") and (
                self.refresh_due or (want_true != self.last_true and not o.on_growth)):
            # same aggregates; coarse operators, smoothers and coarse LU of this step's matrix.
            # Near a (stable) solution the true Hessian is positive definite and preconditions
            # itself best; in the trust-region phase it may be indefinite, and the trust-region
            # norm needs a positive definite preconditioner: the PSD matrix then
            t0 = time.perf_counter()
            if h_psd is None and not (near and not self.trust):
                h_psd = self.psd_matrix()
            self.prec.refresh(h_psd if h_psd is not None else h)
            self.tm["amg_refresh"] += time.perf_counter() - t0
            self.counters["refresh"] += 1
            refreshed = True
        return h, refreshed

    def psd_matrix(self):
        """The PSD Hessian at the current positions (timed as Hessian assembly)."""
        t0 = time.perf_counter()
        h = self.pattern.fill(self.energy.bond_blocks(self.x, psd=True))
        self.tm["hessian"] += time.perf_counter() - t0
        return h

    def trust_step(self, it, h, gflat, gnorm, tol, eta, budget) -> _Step | MinimizeResult | None:
        """A trust-region step on the true Hessian ``h``; a result where none can be formed, None
        where nodes were relaxed instead."""
        o = self.opt
        t0 = time.perf_counter()
        try:
            out = trust_region_step(self.evaluate, h, self.prec, self.x, self.free, self.ev, gflat, gnorm,
                                    self.radius, eta, budget, o.max_step)
        except ValueError:
            # a hierarchy refreshed with the true Hessian was not positive definite: from
            # now on precondition with the PSD matrix (the region's norm needs SPD)
            self.trust = True
            t1 = time.perf_counter()
            self.prec.refresh(self.psd_matrix())
            self.tm["amg_refresh"] += time.perf_counter() - t1
            self.counters["refresh"] += 1
            t0 += time.perf_counter() - t1          # the refresh is not CG time
            try:
                out = trust_region_step(self.evaluate, h, self.prec, self.x, self.free, self.ev, gflat, gnorm,
                                        self.radius, eta, budget, o.max_step)
            except ValueError as exc:
                # not even the PSD matrix's hierarchy is positive definite here (a nearly
                # singular Hessian): a typed failure, never an exception out of minimize
                return self.finish(NO_STEP, it, f"trust-region step impossible: {exc}")
        self.tm["cg"] += time.perf_counter() - t0 - out.evaluate_s
        self.counters["cg"] += out.cg_iterations
        if out.accepted is None:
            if self.escape(tol):
                return None
            return self.finish(NO_STEP, it, "the trust region shrank to nothing: no step lowers the energy or "
                                            "the gradient")
        self.radius = out.radius
        alpha, ev_new, x_new = out.accepted
        self.resolvable = out.resolvable
        return _Step("true", alpha, ev_new, x_new, out.cg_iterations, out.cg_status)

    def psd_step(self, it, h, gflat, gnorm, eta, budget) -> _Step | MinimizeResult | None:
        """CG on the PSD Hessian ``h`` and a line search along its direction; where the line search
        fails, ``"auto"`` goes on in the trust-region phase (None), the others end (a result)."""
        o = self.opt
        t0 = time.perf_counter()
        p, info = pcg(h, -gflat, self.prec.apply, rtol=eta, maxiter=budget)
        self.tm["cg"] += time.perf_counter() - t0
        self.counters["cg"] += info.iterations
        descent = dot_flat(p, gflat)
        if descent >= 0 or not np.all(np.isfinite(p)):
            p = -gflat / max(np.sqrt(np.max(np.abs(self.ev.gradient))), 1.0)   # steepest descent, safe
            descent = dot_flat(p, gflat)
        step = p.reshape(-1, 3)
        longest = row_norm_max(step)
        if longest > o.max_step:
            step = step * (o.max_step / longest)
            descent *= o.max_step / longest
        try:
            room = o.max_step / max(row_norm_max(step), 1e-300)
            alpha, ev_new, x_new = line_search(self.evaluate, self.x, self.free, step, self.ev, descent, gnorm,
                                               max_alpha=min(o.max_extrapolation, room),
                                               tension_cap=o.tension_growth if o.tension_growth > 0 else np.inf)
        except LineSearchFailed as exc:
            if o.hessian == "auto":
                self.trust = True        # the PSD model is no longer good enough here
                return None
            return self.finish(NO_STEP, it, str(exc))
        self.resolvable = -alpha * descent > RESOLVABLE_FACTOR * energy_noise(self.ev)
        return _Step("psd", alpha, ev_new, x_new, info.iterations, info.status)

    def update_refresh_rule(self, step: _Step, refreshed: bool, want_true: bool) -> None:
        """Whether the next iteration refreshes the kept hierarchy."""
        o = self.opt
        cg_its = step.cg_iterations
        if ((step.kind == "true" and self.trust) or o.on_growth) and _TRUST_REFRESH_GROWTH > 0:
            # the trust-region phase preconditions with the PSD matrix, which changes little
            # from step to step: refresh (a PSD assembly plus the Galerkin products) only
            # once CG needs clearly more iterations than just after the last refresh
            if refreshed or (not o.on_growth and (self.cg_after_refresh is None or want_true != self.last_true)):
                self.cg_after_refresh = max(cg_its, 1)
            elif self.cg_after_refresh is None:      # on-growth: a handed-in hierarchy's fresh count
                self.cg_after_refresh = getattr(self.prec, "cg_fresh", None) or max(cg_its, 1)
            self.refresh_due = (cg_its > _TRUST_REFRESH_GROWTH * self.cg_after_refresh + _TRUST_REFRESH_SLACK
                                or step.cg_status in _CG_FAILED)
        else:
            self.refresh_due = cg_its > _REFRESH_AFTER_CG or step.cg_status in _CG_FAILED
            self.cg_after_refresh = None
        self.last_true = want_true

    def update_rebuild_rule(self, step: _Step, near: bool) -> None:
        """Whether the next iteration sets up a new hierarchy (CG has slowed down too much)."""
        cg_its = step.cg_iterations
        if self.cg_after_setup is None:
            self.cg_after_setup = max(cg_its, 1)
            if self.opt.on_growth and hasattr(self.prec, "refresh"):
                if getattr(self.prec, "cg_fresh", None) is None or self.counters["amg"]:
                    self.prec.cg_fresh = self.cg_after_setup      # how fast CG was with this hierarchy fresh
                self.cg_after_setup = self.prec.cg_fresh
        elif (step.cg_status == "maxiter" and near) or cg_its > max(_REBUILD_MIN_CG,
                                                                   _REBUILD_GROWTH * self.cg_after_setup):
            self.rebuild = True

    def advance(self, it: int, step: _Step, res: float, tol: float, gnorm: float, eta: float) -> None:
        """Move to the step's positions and report the iteration to the callback."""
        ratio = res and row_norm_max(step.ev.gradient[self.free]) / res
        self.slow = self.slow + 1 if (step.kind == "psd" and ratio > _SLOW_RATIO) else 0
        self.x, self.ev = step.x, step.ev
        self.gnorm_prev, self.eta_prev = gnorm, eta
        if self.opt.callback is not None:
            self.opt.callback(IterationInfo(it + 1, self.ev.energy, row_norm_max(self.ev.gradient[self.free]), tol,
                                            step.alpha, step.kind, step.cg_iterations,
                                            time.perf_counter() - self.t_start,
                                            self.radius if step.kind == "true" else float("nan"), step.cg_status))

    def escape(self, tol: float) -> bool:
        """Newton stalls: move the nodes out of balance (against their own bonds or the global
        tolerance) one at a time, worst first (at most ``_ESCAPES`` rounds); True when a node
        moved, so Newton goes on from there (with a fresh progress count and no trust radius)."""
        if self.counters["escapes"] >= _ESCAPES or not hasattr(self.energy, "node_energy"):
            return False
        self.counters["escapes"] += 1
        nodes, q = local_residuals_function(self.energy, self.free, self.floor)(self.ev)
        g = self.ev.gradient[nodes]
        bad = (q > self.opt.local_rtol) | (np.sqrt(np.einsum("ij,ij->i", g, g)) > tol)
        failing = nodes[bad][np.argsort(-q[bad])][:_ESCAPE_NODES]
        x_new, moved = relax_nodes(self.energy, self.x, failing, self.external)
        if not moved:
            return False
        self.counters["relaxed"] += moved
        self.x, self.ev = x_new, self.evaluate(x_new)
        self.best_res, self.no_progress, self.radius = np.inf, 0, np.inf
        return True

    def finish(self, status: int, it: int, extra: str = "") -> MinimizeResult:
        """The result at the current positions, with status ``status`` after ``it`` iterations."""
        o, ev, free = self.opt, self.ev, self.free
        g = ev.gradient[free] if np.isfinite(ev.energy) else np.full((int(free.sum()), 3), np.nan)
        res = row_norm_max(g) if np.isfinite(ev.energy) else np.inf
        fmax = ev.max_bond_force if np.isfinite(ev.energy) else np.nan
        msg = STATUS_MESSAGES[status] + (f" ({extra})" if extra else "")
        self.x.flags.writeable = False
        counters = self.counters
        return MinimizeResult(
            message=msg, success=status == CONVERGED, status=status, positions=self.x, energy=ev.energy,
            max_residual=res, max_bond_force=fmax,
            tolerance=max(o.rtol * fmax, o.atol) if np.isfinite(fmax) else np.nan,
            iterations=it, cg_iterations=counters["cg"], amg_setups=counters["amg"],
            true_hessian_steps=counters["true"], psd_hessian_steps=counters["psd"],
            wall_s=time.perf_counter() - self.t_start, timings={k: round(v, 4) for k, v in self.tm.items()},
            residual_history=tuple(self.history), preconditioner=self.prec,
            max_local_residual=self.local_of(ev) if np.isfinite(ev.energy) else np.inf, local_rtol=o.local_rtol,
            peak_memory_mb=peak_memory_mb(), relaxed_nodes=counters["relaxed"])


def minimize(energy: SpringEnergy, x0: np.ndarray, fixed: np.ndarray | None = None, *,
             external: np.ndarray | None = None, rtol: float = 1e-8, atol: float = 1e-12,
             max_iter: int = 100, hessian: str = "auto", switch_rtol: float = 1e-3,
             max_step: float = 1.0, cg_maxiter: int = 400, cg_maxiter_far: int = 60,
             callback: Callable[[IterationInfo], None] | None = None,
             preconditioner: AMGPreconditioner | None = None,
             rigid_modes: bool = False, max_extrapolation: float = 8.0,
             amg_refresh: bool | str = True, tension_growth: float = 4.0,
             local_rtol: float | None = None) -> MinimizeResult:
    """Minimise the network energy over the free nodes, fixed nodes held at ``x0``.

    Parameters
    ----------
    energy
        The network energy.
    x0
        ``(N, 3)`` initial positions; rows of fixed nodes are their prescribed positions.
    fixed
        Boolean mask of nodes held in place (a periodic network may fix one node to remove
        its translations; fixing none leaves the Hessian singular).
    external
        Optional ``(N, 3)`` external forces (the energy gains ``-external . x``).
    rtol, atol
        Converged when the largest force norm on a free node is at most
        ``max(rtol * max_bond_force, atol)`` (and the local test of ``local_rtol`` holds).
    hessian
        ``"auto"`` (PSD far from the solution, true near it), ``"psd"`` or ``"true"``.
    switch_rtol
        Relative residual below which ``"auto"`` uses the true Hessian.
    max_step
        Largest node displacement of one Newton step (the step is scaled down to it).
    cg_maxiter, cg_maxiter_far
        CG iteration caps near the solution and far from it (residual above ``switch_rtol``),
        where an approximate Newton direction is enough.
    callback
        Called with an :class:`IterationInfo` after each iteration; never printed here.
    preconditioner
        An AMG hierarchy to start from (it is rebuilt when CG slows down).
    max_extrapolation
        Longest multiple of an accepted full Newton step tried while the energy falls.
    amg_refresh
        Re-target a kept AMG hierarchy to each new Newton matrix (Galerkin coarse operators,
        smoothers, coarse LU; prolongators kept) instead of preconditioning with the matrix
        it was built for. A refresh costs a fraction of a setup and keeps CG counts near those
        of a fresh hierarchy. ``"on-growth"``: only once a solve needs clearly more CG iterations
        than the first after the last refresh (the trust phase's rule, everywhere), none at
        the start or at the switch to the true Hessian; the CG count of a fresh hierarchy
        travels with it (``cg_fresh``), so a hierarchy handed from solve to solve is rebuilt
        when it has gone stale. Meant for a sequence of nearby problems (a probe's small
        forces) whose matrices hardly change (docs/nsim3d.md, "Weak forces without AMG setups").
    tension_growth
        While the energy decides the line search, a step that multiplies the largest bond
        tension by more than this is shortened (halving, down to 1/8 of the Newton step):
        from an affine start the first Newton step otherwise stretches exponential springs
        by orders of magnitude, and the next steps creep back by ~1/mu each. 0 disables it.
    rigid_modes
        Give AMG the six rigid-body modes as near-null space (default: the three
        translations pyamg takes for 3x3 blocks; cheaper setup, similar CG counts).
    local_rtol
        Converged also needs every free node in equilibrium against its own force scale:
        ``|force on node i| <= local_rtol * max(largest |tension| of i's bonds, atol / local_rtol)``
        (the floor: no node is asked for less than ``atol``; ``max_local_residual`` of the
        result). Default ``100 * rtol`` (1e-6 at the default ``rtol``, so a loose ``rtol`` stays
        loose), ``inf`` for ``rtol = 0``; ``inf`` disables the test. Far-field forces are orders
        of magnitude below the cell's, so ``rtol`` alone can leave them wrong.
    """
    if hessian not in ("auto", "psd", "true"):
        raise DomainError(f"hessian must be 'auto', 'psd' or 'true', got {hessian!r}")
    if not (rtol >= 0 and atol >= 0 and rtol + atol > 0):
        raise DomainError(f"rtol and atol must be >= 0 and not both 0, got {rtol}, {atol}")
    if amg_refresh not in (True, False, "on-growth"):
        raise DomainError(f"amg_refresh must be True, False or 'on-growth', got {amg_refresh!r}")
    if local_rtol is None:
        local_rtol = 100.0 * rtol if rtol > 0 else np.inf
    if not local_rtol > 0:
        raise DomainError(f"local_rtol must be > 0 (inf disables the test), got {local_rtol}")
    x, fixed = _check_inputs(energy, x0, fixed, external)
    opt = _Settings(rtol=rtol, atol=atol, max_iter=max_iter, hessian=hessian, switch_rtol=switch_rtol,
                    max_step=max_step, cg_maxiter=cg_maxiter, cg_maxiter_far=cg_maxiter_far, callback=callback,
                    rigid_modes=rigid_modes, max_extrapolation=max_extrapolation, amg_refresh=amg_refresh,
                    on_growth=amg_refresh == "on-growth", tension_growth=tension_growth, local_rtol=local_rtol)
    run = _Newton(energy, ~fixed, external, opt, x)
    if not np.isfinite(run.ev.energy):
        return run.finish(INVALID_START, 0)
    run.start(preconditioner)
    for it in range(max_iter + 1):
        result = run.iterate(it)
        if result is not None:
            return result
    return run.finish(MAX_ITER, max_iter)
