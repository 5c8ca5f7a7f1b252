"""Newton-Krylov energy minimisation of spring networks, with load continuation.

Strategy (each part answers a failure seen in prototypes):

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
* :func:`continuation` moves the boundary in load steps, with a secant predictor and
  step halving on failure; intermediate steps are solved loosely, the last one tightly.

Non-convergence is returned as ``success=False`` with a status and message, never raised.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from nsim_theory.errors import DomainError

from .energy import Evaluation, SpringEnergy
from .equilibrium import local_residual_function, local_residuals_function
from .linalg import AMGPreconditioner, pcg, steihaug

__all__ = ["MinimizeResult", "IterationInfo", "ContinuationResult", "minimize", "continuation",
           "STATUS_MESSAGES", "peak_memory_mb"]

#: status code -> message, in the manner of scipy.optimize
STATUS_MESSAGES = {
    0: "converged: largest free-node force below tolerance",
    1: "maximum number of Newton iterations reached",
    2: "line search found no acceptable step",
    3: "stalled: the residual stopped decreasing (float64 noise floor?)",
    4: "the initial configuration is outside the spring law's domain (or overflows)",
    5: "load continuation failed: step size fell below its minimum",
}


@dataclass(frozen=True)
class IterationInfo:
    """What a progress callback sees after each Newton iteration."""

    iteration: int
    energy: float
    max_residual: float
    tolerance: float
    step: float
    hessian: str            # "psd" or "true"
    cg_iterations: int
    elapsed_s: float
    trust_radius: float = float("nan")     # after a trust-region step (preconditioner norm)
    cg_status: str = ""                     # how the step's CG ended (Steihaug: boundary, ...)


@dataclass(frozen=True, repr=False)
class MinimizeResult:
    """Outcome of :func:`minimize` (fields in the manner of ``scipy.optimize.OptimizeResult``)."""

    message: str
    success: bool
    status: int
    positions: np.ndarray
    energy: float
    max_residual: float             # largest force norm on a free node
    max_bond_force: float           # largest |tension|
    tolerance: float                # the residual the run had to reach
    iterations: int
    cg_iterations: int
    amg_setups: int
    true_hessian_steps: int
    psd_hessian_steps: int
    wall_s: float
    timings: dict = field(default_factory=dict)
    residual_history: tuple = ()
    #: the AMG hierarchy last used (lets a continuation step or a probe reuse it)
    preconditioner: object = field(default=None, repr=False, compare=False)
    #: largest over free nodes of |force on the node| / largest |tension| of its own bonds
    max_local_residual: float = np.nan
    local_rtol: float = np.inf      # the local residual the run had to reach
    #: the process's peak resident memory when the run ended (MB; None where unknown)
    peak_memory_mb: float | None = None
    #: nodes moved one at a time off a saddle of their own bonds (:func:`_relax_nodes`)
    relaxed_nodes: int = 0

    @property
    def relative_residual(self) -> float:
        return self.max_residual / self.max_bond_force if self.max_bond_force > 0 else self.max_residual

    def summary(self) -> dict:
        """Plain numbers for logs and JSON (no arrays)."""
        return {"success": self.success, "status": self.status, "message": self.message,
                "energy": self.energy, "max_residual": self.max_residual,
                "max_bond_force": self.max_bond_force, "relative_residual": self.relative_residual,
                "max_local_residual": self.max_local_residual, "local_rtol": self.local_rtol,
                "tolerance": self.tolerance, "iterations": self.iterations,
                "cg_iterations": self.cg_iterations, "amg_setups": self.amg_setups,
                "true_hessian_steps": self.true_hessian_steps,
                "psd_hessian_steps": self.psd_hessian_steps, "relaxed_nodes": self.relaxed_nodes,
                "wall_s": self.wall_s,
                # measurements of this run that vary run to run: timings and the peak memory
                "timings": {**self.timings, "peak_memory_mb": self.peak_memory_mb}}

    def __repr__(self) -> str:
        return (f"MinimizeResult(message={self.message!r}, success={self.success}, status={self.status}, "
                f"max_residual={self.max_residual:.3e}, max_bond_force={self.max_bond_force:.3e}, "
                f"max_local_residual={self.max_local_residual:.3e}, "
                f"iterations={self.iterations}, wall_s={self.wall_s:.2f})")


def peak_memory_mb() -> float | None:
    """Peak resident memory of this process so far, in MB (``resource.getrusage``; None where
    the platform has no ``resource`` module)."""
    try:
        import resource
    except ImportError:
        return None
    import sys
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(peak / (2 ** 20 if sys.platform == "darwin" else 2 ** 10), 1)    # bytes on macOS, KiB on Linux


def _row_norm_max(g: np.ndarray) -> float:
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", g, g)))) if g.size else 0.0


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


class _LineSearchFailed(Exception):
    pass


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
        it was built for. A refresh costs ~1/4 of a setup and keeps CG counts near those of
        a fresh hierarchy. ``"on-growth"``: only once a solve needs clearly more CG iterations
        than the first after the last refresh (the trust phase's rule, everywhere), none at
        the start or at the switch to the true Hessian; the CG count of a fresh hierarchy
        travels with it (``cg_fresh``), so a hierarchy handed from solve to solve is rebuilt
        when it has gone stale. For a sequence of nearby problems (a probe's small forces)
        whose matrices hardly change: at R = 25.5 a weak-regime force took 2.3 s CPU against
        4.2 s (docs/nsim3d.md, "Weak forces without AMG setups").
    tension_growth
        While the energy decides the line search, a step that multiplies the largest bond
        tension by more than this is shortened (halving, down to 1/8 of the Newton step):
        from an affine start the first Newton step otherwise stretched exponential springs
        ~300x (12.7 -> 3500 at R = 12) and the next 4-5 steps crept back by ~1/mu each.
        0 disables it.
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
    on_growth = amg_refresh == "on-growth"
    if local_rtol is None:
        local_rtol = 100.0 * rtol if rtol > 0 else np.inf
    if not local_rtol > 0:
        raise DomainError(f"local_rtol must be > 0 (inf disables the test), got {local_rtol}")
    x, fixed = _check_inputs(energy, x0, fixed, external)
    free = ~fixed
    t_start = time.perf_counter()
    tm = {"evaluate": 0.0, "hessian": 0.0, "amg_setup": 0.0, "amg_refresh": 0.0, "cg": 0.0}

    def evaluate(y: np.ndarray) -> Evaluation:
        t0 = time.perf_counter()
        ev = energy.evaluate(y, external)
        tm["evaluate"] += time.perf_counter() - t0
        return ev

    ev = evaluate(x)
    prec = None
    history: list[float] = []
    counters = {"cg": 0, "amg": 0, "true": 0, "psd": 0, "refresh": 0, "relaxed": 0, "escapes": 0}

    floor = atol / local_rtol if 0 < local_rtol < np.inf else atol * 1e6
    local_of = local_residual_function(energy, free, floor)

    def escape(tol: float) -> bool:
        """Newton stalls: move the nodes out of balance (against their own bonds or the global
        tolerance) one at a time, worst first (at most ``_ESCAPES`` rounds); True when a node
        moved, so Newton goes on from there."""
        nonlocal x, ev
        if counters["escapes"] >= _ESCAPES or not hasattr(energy, "node_energy"):
            return False
        counters["escapes"] += 1
        nodes, q = local_residuals_function(energy, free, floor)(ev)
        g = ev.gradient[nodes]
        bad = (q > local_rtol) | (np.sqrt(np.einsum("ij,ij->i", g, g)) > tol)
        failing = nodes[bad][np.argsort(-q[bad])][:_ESCAPE_NODES]
        x_new, moved = _relax_nodes(energy, x, failing, external)
        if not moved:
            return False
        counters["relaxed"] += moved
        x, ev = x_new, evaluate(x_new)
        return True

    def finish(status: int, it: int, extra: str = "") -> MinimizeResult:
        g = ev.gradient[free] if np.isfinite(ev.energy) else np.full((int(free.sum()), 3), np.nan)
        res = _row_norm_max(g) if np.isfinite(ev.energy) else np.inf
        fmax = ev.max_bond_force if np.isfinite(ev.energy) else np.nan
        msg = STATUS_MESSAGES[status] + (f" ({extra})" if extra else "")
        x.flags.writeable = False
        return MinimizeResult(
            message=msg, success=status == 0, status=status, positions=x, energy=ev.energy,
            max_residual=res, max_bond_force=fmax, tolerance=max(rtol * fmax, atol) if np.isfinite(fmax) else np.nan,
            iterations=it, cg_iterations=counters["cg"], amg_setups=counters["amg"],
            true_hessian_steps=counters["true"], psd_hessian_steps=counters["psd"],
            wall_s=time.perf_counter() - t_start, timings={k: round(v, 4) for k, v in tm.items()},
            residual_history=tuple(history), preconditioner=prec,
            max_local_residual=local_of(ev) if np.isfinite(ev.energy) else np.inf, local_rtol=local_rtol,
            peak_memory_mb=peak_memory_mb(), relaxed_nodes=counters["relaxed"])

    if not np.isfinite(ev.energy):
        return finish(4, 0)

    pattern = energy.pattern(free)
    points = energy.network.positions[free]
    prec = preconditioner if (preconditioner is not None and preconditioner.shape[0] == 3 * pattern.n_free) else None
    rebuild = prec is None
    cg_after_setup: int | None = None
    gnorm_prev = None
    eta_prev = 0.5
    slow = 0
    best_res = np.inf
    no_progress = 0
    refresh_due = not on_growth     # a hierarchy handed in was built for another matrix
    cg_after_refresh = None
    last_true = False
    trust = False                   # sticky: the trust-region phase on the true Hessian (auto)
    radius = np.inf                 # trust radius (preconditioner norm); inf: Newton until a step fails
    resolvable = True               # whether the last step's energy change was above float64 noise

    for it in range(max_iter + 1):
        g = ev.gradient[free]
        res = _row_norm_max(g)
        fmax = ev.max_bond_force
        tol = max(rtol * fmax, atol)
        history.append(res)
        local = local_of(ev) if (res <= tol and local_rtol < np.inf) else 0.0
        if res <= tol and local <= local_rtol:
            return finish(0, it)
        if it == max_iter:
            return finish(1, it, _unmet(res, tol, local, local_rtol))
        if res < 0.999 * best_res:
            best_res, no_progress = res, 0
        elif not resolvable or res <= tol:
            # the energy no longer tells progress (or only the local criterion is unmet)
            no_progress += 1
            if no_progress >= 8:
                if escape(tol):
                    best_res, no_progress, radius = np.inf, 0, np.inf
                    continue
                return finish(3, it, _unmet(res, tol, local, local_rtol))

        gflat = g.ravel()
        gnorm = float(np.sqrt(np.multiply(gflat, gflat).sum()))
        # --- which Hessian
        near = res <= switch_rtol * max(fmax, atol)
        # once in the true-Hessian phase, stay: alternating with PSD steps whenever the residual
        # crossed switch_rtol again was how the R = 40 pinned sphere stalled at ~1.5e-3 (issue 14)
        trust = trust or (hessian == "auto" and (slow >= 2 or near))
        want_true = hessian == "true" or (hessian == "auto" and (near or trust))
        t0 = time.perf_counter()
        h_psd = None
        refreshed = rebuild
        if not want_true or rebuild:
            h_psd = pattern.fill(energy.bond_blocks(x, psd=True))
        h = pattern.fill(energy.bond_blocks(x, psd=False)) if want_true else h_psd
        tm["hessian"] += time.perf_counter() - t0
        if rebuild:
            t0 = time.perf_counter()
            prec = AMGPreconditioner(h_psd, points if rigid_modes else None)
            tm["amg_setup"] += time.perf_counter() - t0
            counters["amg"] += 1
            rebuild = False
            cg_after_setup = None
        elif amg_refresh and hasattr(prec, "refresh") and (refresh_due or (want_true != last_true and not on_growth)):
            # same aggregates; coarse operators, smoothers and coarse LU of this step's matrix.
            # Near a (stable) solution the true Hessian is positive definite and preconditions
            # itself best; in the trust-region phase it may be indefinite, and the trust-region
            # norm needs a positive definite preconditioner: the PSD matrix then
            t0 = time.perf_counter()
            if h_psd is None and not (near and not trust):
                h_psd = _psd_for_refresh(energy, pattern, x, tm)
            prec.refresh(h_psd if h_psd is not None else h)
            tm["amg_refresh"] += time.perf_counter() - t0
            counters["refresh"] += 1
            refreshed = True
        # --- forcing term (Eisenstat-Walker, choice 2), not below what the tolerance needs
        if gnorm_prev is None:
            eta = _ETA_MAX
        else:
            eta = 0.9 * (gnorm / gnorm_prev) ** 2
            if 0.9 * eta_prev ** 2 > 0.1:
                eta = max(eta, 0.9 * eta_prev ** 2)
        eta = float(np.clip(eta, 1e-10, _ETA_MAX))
        eta = max(eta, min(_ETA_MAX, 0.1 * tol / max(res, 1e-300)))
        if res <= tol:          # only the local criterion is unmet: solve tighter
            eta = min(eta, 1e-3)
        # far from the solution a rough direction is enough: bound the CG work there
        budget = cg_maxiter if (near or trust) else min(cg_maxiter, cg_maxiter_far)
        t0 = time.perf_counter()
        if want_true:
            kind = "true"
            try:
                out = _trust_region_step(evaluate, h, prec, x, free, ev, gflat, gnorm, radius, eta, budget,
                                         max_step)
            except ValueError:
                # a hierarchy refreshed with the true Hessian was not positive definite: from
                # now on precondition with the PSD matrix (the region's norm needs SPD)
                trust = True
                t1 = time.perf_counter()
                prec.refresh(_psd_for_refresh(energy, pattern, x, tm))
                tm["amg_refresh"] += time.perf_counter() - t1
                counters["refresh"] += 1
                t0 += time.perf_counter() - t1          # the refresh is not CG time
                try:
                    out = _trust_region_step(evaluate, h, prec, x, free, ev, gflat, gnorm, radius, eta, budget,
                                             max_step)
                except ValueError as exc:
                    # not even the PSD matrix's hierarchy is positive definite here (a nearly
                    # singular Hessian): a typed failure, never an exception out of minimize
                    return finish(2, it, f"trust-region step impossible: {exc}")
            cg_its, cg_status = out.cg_iterations, out.cg_status
            tm["cg"] += time.perf_counter() - t0 - out.evaluate_s
            counters["cg"] += cg_its
            if out.accepted is None:
                if escape(tol):
                    best_res, no_progress, radius = np.inf, 0, np.inf
                    continue
                return finish(2, it, "the trust region shrank to nothing: no step lowers the energy or "
                                     "the gradient")
            radius = out.radius
            alpha, ev_new, x_new = out.accepted
            resolvable = out.resolvable
        else:
            kind = "psd"
            p, info = pcg(h, -gflat, prec.apply, rtol=eta, maxiter=budget)
            tm["cg"] += time.perf_counter() - t0
            cg_its, cg_status = info.iterations, info.status
            counters["cg"] += cg_its
            descent = _dot_flat(p, gflat)
            if descent >= 0 or not np.all(np.isfinite(p)):
                p = -gflat / max(np.sqrt(np.max(np.abs(ev.gradient))), 1.0)   # steepest descent, safe
                descent = _dot_flat(p, gflat)
            step = p.reshape(-1, 3)
            longest = _row_norm_max(step)
            if longest > max_step:
                step = step * (max_step / longest)
                descent *= max_step / longest
            try:
                room = max_step / max(_row_norm_max(step), 1e-300)
                alpha, ev_new, x_new = _line_search(evaluate, x, free, step, ev, descent, gnorm,
                                                    max_alpha=min(max_extrapolation, room),
                                                    tension_cap=tension_growth if tension_growth > 0 else np.inf)
            except _LineSearchFailed as exc:
                if hessian == "auto":
                    trust = True        # the PSD model is no longer good enough here
                    continue
                return finish(2, it, str(exc))
            resolvable = -alpha * descent > 1e3 * _noise(ev)
        if ((kind == "true" and trust) or on_growth) and _TRUST_REFRESH_GROWTH > 0:
            # the trust-region phase preconditions with the PSD matrix, which changes little
            # from step to step: refresh (a PSD assembly plus the Galerkin products) only
            # once CG needs clearly more iterations than just after the last refresh
            if refreshed or (not on_growth and (cg_after_refresh is None or want_true != last_true)):
                cg_after_refresh = max(cg_its, 1)
            elif cg_after_refresh is None:      # on-growth: a handed-in hierarchy's fresh count
                cg_after_refresh = getattr(prec, "cg_fresh", None) or max(cg_its, 1)
            refresh_due = cg_its > _TRUST_REFRESH_GROWTH * cg_after_refresh + 4 or cg_status in ("maxiter", "breakdown")
        else:
            refresh_due = cg_its > _REFRESH_AFTER_CG or cg_status in ("maxiter", "breakdown")
            cg_after_refresh = None
        last_true = want_true
        counters[kind] += 1
        if cg_after_setup is None:
            cg_after_setup = max(cg_its, 1)
            if on_growth and hasattr(prec, "refresh"):
                if getattr(prec, "cg_fresh", None) is None or counters["amg"]:
                    prec.cg_fresh = cg_after_setup      # how fast CG was with this hierarchy fresh
                cg_after_setup = prec.cg_fresh
        elif (cg_status == "maxiter" and near) or cg_its > max(30, 3 * cg_after_setup):
            rebuild = True
        ratio = res and _row_norm_max(ev_new.gradient[free]) / res
        slow = slow + 1 if (kind == "psd" and ratio > 0.5) else 0
        x, ev = x_new, ev_new
        gnorm_prev, eta_prev = gnorm, eta
        if callback is not None:
            callback(IterationInfo(it + 1, ev.energy, _row_norm_max(ev.gradient[free]), tol, alpha, kind,
                                   cg_its, time.perf_counter() - t_start,
                                   radius if kind == "true" else float("nan"), cg_status))
    return finish(1, max_iter)


#: rounds of :func:`_relax_nodes` one minimisation may try, and nodes per round
_ESCAPES, _ESCAPE_NODES = 3, 256


def _relax_nodes(energy, x: np.ndarray, nodes: np.ndarray, external) -> tuple[np.ndarray, int]:
    """Move each of ``nodes`` alone, its neighbours held (nonlinear Gauss-Seidel), to a minimum
    of its own bonds' energy, by scipy's trust-region method on the exact 3x3 Hessian, which
    leaves a saddle along negative curvature. Why: a node held by nearly slack compressed
    bonds (tensions ~ -1 beside 1e6 in a strained box) can sit on a saddle that the global
    trust region, measured in a norm dominated by the stiff bonds and judged by an energy
    whose changes are float64 noise there, cannot leave (the volume-conserving box at
    gamma = 0.46 stalled at a local residual of 7e-4). A move is kept only if it lowers
    the node's own energy; returns the new positions and how many nodes moved."""
    from scipy.optimize import minimize as scipy_minimize
    x = np.array(x, dtype=float)
    moved = 0
    for node in np.asarray(nodes, dtype=int):
        local = energy.node_energy(x, int(node), external)
        e0 = local(x[node])[0]
        with np.errstate(all="ignore"):
            out = scipy_minimize(lambda y: local(y)[0], x[node], jac=lambda y: local(y)[1],
                                 hess=lambda y: local(y)[2], method="trust-exact",
                                 options={"gtol": 1e-14, "maxiter": 200, "initial_trust_radius": 1e-3,
                                          "max_trust_radius": 0.25})
        if np.all(np.isfinite(out.x)) and local(out.x)[0] < e0:
            x[node] = out.x
            moved += 1
    return x, moved


def _unmet(res: float, tol: float, local: float, local_rtol: float) -> str:
    if res > tol:
        return f"residual {res:.3e} > tolerance {tol:.3e}"
    return f"max local residual {local:.3e} > {local_rtol:.1e}"


def _noise(ev: Evaluation) -> float:
    """Float64 rounding of the summed energy: below ~1e3 times this an energy change is noise."""
    return 64 * np.finfo(float).eps * max(ev.energy_scale, abs(ev.energy))


def _psd_for_refresh(energy, pattern, x, tm):
    t0 = time.perf_counter()
    h = pattern.fill(energy.bond_blocks(x, psd=True))
    tm["hessian"] += time.perf_counter() - t0
    return h


@dataclass
class _TrustOutcome:
    accepted: tuple | None          # (step scale, evaluation, positions) or None: no step found
    radius: float
    resolvable: bool
    cg_iterations: int
    cg_status: str
    evaluate_s: float


def _trust_region_step(evaluate, h, prec, x, free, ev, gflat, gnorm, radius, eta, budget, max_step,
                       max_tries: int = 30) -> _TrustOutcome:
    """One trust-region Newton iteration on the (possibly indefinite) true Hessian ``h``.

    The step minimises the quadratic model within ``radius`` (Steihaug-CG, the trust region
    measured in the norm of the AMG preconditioner of the PSD Hessian, i.e. roughly the
    elastic energy norm); it is accepted by the ratio of actual to predicted energy
    decrease while the energy change is resolvable in float64, by a decrease of the
    gradient norm below that. A rejected step shrinks the radius and is re-solved on the
    same matrix. Negative curvature is followed to the boundary: this is what lets a
    buckling network snap through instead of stalling on a saddle.
    """
    cg_its, status, t_eval = 0, "converged", 0.0
    noise = _noise(ev)
    full = np.zeros_like(x)
    for _ in range(max_tries):
        s, info = steihaug(h, -gflat, prec.apply, radius, rtol=eta, maxiter=budget)
        cg_its += info.iterations
        status = info.status
        norm = info.norm
        if not np.all(np.isfinite(s)):
            radius = 0.25 * (norm if np.isfinite(norm) else 1.0)
            continue
        step = s.reshape(-1, 3)
        longest = _row_norm_max(step)
        if longest > max_step:          # the node-displacement cap shortens the step itself
            s = s * (max_step / longest)
            norm *= max_step / longest
        hs = h @ s
        pred = _dot_flat(gflat, s) + 0.5 * _dot_flat(s, hs)
        full[free] = s.reshape(-1, 3)
        xt = x + full
        t0 = time.perf_counter()
        evt = evaluate(xt)
        t_eval += time.perf_counter() - t0
        boundary = info.status in ("boundary", "negative_curvature") or not np.isfinite(radius)
        if not np.isfinite(evt.energy):
            radius = 0.25 * norm
            continue
        resolvable = -pred > 1e3 * noise
        if resolvable:
            rho = (evt.energy - ev.energy) / pred if pred < 0 else -1.0
            ok = rho > 1e-4
        else:
            gt = evt.gradient[free].ravel()
            gn = float(np.sqrt(np.multiply(gt, gt).sum()))
            ok = evt.energy - ev.energy <= 2 * noise and gn < gnorm
            rho = 1.0 if ok else 0.0
        if rho < 0.25:
            radius = 0.25 * norm
        elif rho > 0.75 and boundary and np.isfinite(radius):
            radius = max(radius, 2.0 * norm)
        if ok:
            return _TrustOutcome((1.0, evt, xt), radius, resolvable, cg_its, status, t_eval)
        if radius <= 1e-12 * max(np.sqrt(max(-_dot_flat(gflat, s), 0.0)), 1e-300):
            break
    return _TrustOutcome(None, radius, True, cg_its, status, t_eval)


#: a kept AMG hierarchy is refreshed before the next solve once a solve needs more CG iterations
#: than this (-1: before every solve). Measured at R = 25.5 (homogeneous prestrain, loaded VM):
#: refreshing every step 30.3 s / 69 CG, only after solves of > 4 iterations 37.7 s / 111 CG.
#: Pinned sphere R = 25.5, exponential (issue 14, CPU time at load 5): refreshing every PSD step
#: 46.6 s / 247 CG against 53.8 s / 367 CG with the trust phase's rule (refresh once CG needs
#: more than 2x + 4 the iterations after the last refresh) on the PSD path too.
_REFRESH_AFTER_CG = -1

#: in the trust-region phase, refresh once a solve needs more than this factor (+4) times the
#: CG iterations of the first solve after the last refresh (0: refresh every step)
_TRUST_REFRESH_GROWTH = 2.0


def _dot_flat(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.multiply(a, b).sum())


def _extrapolate(evaluate, x, free, step, ev0, descent, ev1, x1, max_alpha):
    """After a full step was accepted, try longer ones while the energy keeps falling.

    Exponential springs relaxing from an overstretched state make Newton creep (each
    step shortens a spring by about 1/mu); doubling the step along the same direction
    costs one energy evaluation and often saves a Newton iteration.
    """
    best = (1.0, ev1, x1)
    g1 = ev1.gradient[free].ravel()
    if float(np.multiply(g1, step.ravel()).sum()) > 0.2 * descent:   # already near the 1D minimum
        return best
    alpha = 2.0
    full = np.zeros_like(x)
    while alpha <= max_alpha:
        full[free] = alpha * step
        xt = x + full
        evt = evaluate(xt)
        if not (np.isfinite(evt.energy) and evt.energy < best[1].energy):
            break
        best = (alpha, evt, xt)
        alpha *= 2.0
    return best


#: largest (and first) inexact-Newton forcing term; 0.01 was measured no faster (more CG, same its)
_ETA_MAX = 0.1


def _line_search(evaluate, x, free, step, ev0: Evaluation, descent: float, gnorm0: float,
                 max_alpha: float = 1.0, tension_cap: float = np.inf):
    """Backtracking on the energy where its change is resolvable, on |gradient| below that."""
    noise = 64 * np.finfo(float).eps * max(ev0.energy_scale, abs(ev0.energy))
    alpha = 1.0
    capped = None       # the first acceptable step that broke the tension cap
    full = np.zeros_like(x)
    for _ in range(40):
        full[free] = alpha * step
        xt = x + full
        evt = evaluate(xt)
        if np.isfinite(evt.energy):
            pred = alpha * descent
            de = evt.energy - ev0.energy
            gt = evt.gradient[free].ravel()
            gn = float(np.sqrt(np.multiply(gt, gt).sum()))
            if -pred > 1e3 * noise:
                if de <= 1e-4 * pred and tension_cap < np.inf and \
                        evt.max_bond_force > tension_cap * max(ev0.max_bond_force, 1e-300):
                    # acceptable, but it multiplies the largest tension: the linear model
                    # overshoots an exponential spring; try shorter steps down to 1/8
                    if capped is None:
                        capped = (alpha, evt, xt)
                    if alpha > 0.125:
                        alpha *= 0.5
                        continue
                    alpha, evt, xt = capped
                if de <= 1e-4 * pred:
                    if alpha == 1.0 and max_alpha > 1.0:
                        return _extrapolate(evaluate, x, free, step, ev0, descent, evt, xt, max_alpha)
                    return alpha, evt, xt
                # quadratic interpolation of phi(alpha), safeguarded
                denom = 2.0 * (de - pred)
                new = -descent * alpha * alpha / denom if denom > 0 else 0.5 * alpha
                alpha = float(np.clip(new, 0.1 * alpha, 0.5 * alpha))
            else:
                if de <= 2 * noise and gn <= (1 - 1e-4 * alpha) * gnorm0:
                    return alpha, evt, xt
                alpha *= 0.5
        else:
            alpha *= 0.25
        if alpha < 1e-12:
            break
    raise _LineSearchFailed("no step along the Newton direction lowers the energy or the gradient")


# ----------------------------------------------------------------------------- continuation
@dataclass(frozen=True, repr=False)
class ContinuationResult:
    """Outcome of :func:`continuation`: the final minimisation and the load path taken."""

    message: str
    success: bool
    status: int
    result: MinimizeResult          # the last (full-load) minimisation, or the last attempted
    loads: tuple                    # loads at which a minimisation converged, in order
    step_iterations: tuple          # Newton iterations of each converged step
    failed_loads: tuple             # loads whose attempt failed (then the step was halved)
    wall_s: float
    cg_iterations: int = 0          # CG iterations over all attempts
    amg_setups: int = 0             # AMG setups over all attempts
    #: wall seconds by part (evaluate, hessian assembly, AMG setup/refresh, CG) over all attempts
    timings: dict = field(default_factory=dict)

    @property
    def positions(self) -> np.ndarray:
        return self.result.positions

    @property
    def iterations(self) -> int:
        return int(sum(self.step_iterations)) + (0 if self.success else self.result.iterations)

    def summary(self) -> dict:
        out = self.result.summary()
        out.update({"success": self.success, "status": self.status, "message": self.message,
                    "iterations": self.iterations, "wall_s": self.wall_s,
                    "cg_iterations": self.cg_iterations, "amg_setups": self.amg_setups,
                    "load_steps": len(self.loads), "loads": list(self.loads),
                    "failed_loads": list(self.failed_loads),
                    "timings_all_steps": {k: round(v, 3) for k, v in self.timings.items()}})
        return out

    def __repr__(self) -> str:
        return (f"ContinuationResult(message={self.message!r}, success={self.success}, "
                f"status={self.status}, load_steps={len(self.loads)}, iterations={self.iterations}, "
                f"max_residual={self.result.max_residual:.3e}, wall_s={self.wall_s:.2f})")


def continuation(energy: SpringEnergy, target: Callable[[float], np.ndarray], fixed: np.ndarray, *,
                 steps: int = 1, rtol: float = 1e-8, atol: float = 1e-12, path_rtol: float = 1e-5,
                 max_iter_step: int = 60, min_step: float = 1e-3, grow: float = 1.5,
                 external: Callable[[float], np.ndarray] | None = None,
                 callback: Callable[[float, MinimizeResult], None] | None = None,
                 preconditioner=None, **minimize_options) -> ContinuationResult:
    """Reach load 1 from load 0 in steps, minimising at each.

    Parameters
    ----------
    target
        ``target(s)`` gives ``(N, 3)`` positions at load ``s`` in [0, 1]: its fixed rows are
        prescribed; its free rows are the initial guess of the first step (and the shape of
        the predictor until two steps have converged, a secant after that).
    fixed
        Boolean mask of prescribed nodes.
    steps
        Initial number of equal load steps; a failed step is halved, an easy one grown.
    max_iter_step
        Newton iterations allowed per load step (a snap-through at full load took 34-37 at
        R = 40, so 40 left no margin: a step cut off while it still progresses is work lost).
    path_rtol
        Tolerance of the intermediate steps (the last step uses ``rtol`` and the
        ``local_rtol`` of ``minimize_options``; intermediate steps skip the local test).
    external
        Optional ``external(s)`` forces at load ``s`` (for force-controlled paths).
    callback
        ``callback(s, result)`` after each converged step.
    preconditioner
        The first step's preconditioner (as :func:`minimize` takes it); each later step starts
        from the hierarchy the step before it used.
    """
    if steps < 1:
        raise DomainError(f"steps must be >= 1, got {steps}")
    t0 = time.perf_counter()
    fixed = np.asarray(fixed, dtype=bool)
    free = ~fixed
    s_done = 0.0
    x_done = np.array(target(0.0), dtype=float)
    x_prev, s_prev = None, None
    ds = 1.0 / steps
    loads, iters, failed = [], [], []
    last = None
    prec = preconditioner
    cg_total = amg_total = 0
    parts: dict[str, float] = {}
    while s_done < 1.0:
        s_new = min(1.0, s_done + ds)
        if 1.0 - s_new < 0.25 * ds:
            s_new = 1.0
        guess = np.array(target(s_new), dtype=float)
        if x_prev is not None:
            w = (s_new - s_done) / (s_done - s_prev)
            guess[free] = x_done[free] + w * (x_done[free] - x_prev[free])
        elif s_done > 0.0:
            guess[free] = x_done[free] + (guess[free] - np.asarray(target(s_done))[free])
        final = s_new >= 1.0
        options = dict(minimize_options)
        if not final:       # intermediate steps are loose: no per-node equilibrium test there
            options["local_rtol"] = np.inf
        res = minimize(energy, guess, fixed, external=None if external is None else external(s_new),
                       rtol=rtol if final else path_rtol, atol=atol, max_iter=max_iter_step,
                       preconditioner=prec, **options)
        last = res
        prec = res.preconditioner
        cg_total += res.cg_iterations
        amg_total += res.amg_setups
        for k, v in res.timings.items():
            parts[k] = parts.get(k, 0.0) + v
        if res.success:
            x_prev, s_prev = x_done, s_done
            x_done, s_done = np.array(res.positions), s_new
            loads.append(s_new)
            iters.append(res.iterations)
            if callback is not None:
                callback(s_new, res)
            if res.iterations <= 8:
                ds *= grow
        else:
            failed.append(s_new)
            ds = 0.5 * (s_new - s_done)
            if ds < min_step:
                return ContinuationResult(
                    STATUS_MESSAGES[5] + f" at load {s_new:.4g}: {res.message}", False, 5, res,
                    tuple(loads), tuple(iters), tuple(failed), time.perf_counter() - t0, cg_total, amg_total, parts)
    return ContinuationResult(last.message, last.success, last.status, last, tuple(loads), tuple(iters),
                              tuple(failed), time.perf_counter() - t0, cg_total, amg_total, parts)
