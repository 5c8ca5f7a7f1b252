"""Load continuation: reach a boundary load in steps, one :func:`lattice.solve.minimize` per step.

The boundary moves in load steps with a secant predictor and step halving on failure;
intermediate steps are solved loosely, the last one tightly.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

from nsim_theory.errors import DomainError

from ..network import SpringEnergy
from .newton import minimize
from .results import CONTINUATION_FAILED, ContinuationResult, MinimizeResult, STATUS_MESSAGES

__all__ = ["continuation"]

#: a step that converged in at most this many Newton iterations grows the next one (by ``grow``)
_EASY_STEP_ITERATIONS = 8
#: a remainder of the load path below this fraction of the step size joins the step
_SNAP_TO_END = 0.25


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
        Newton iterations allowed per load step (a snap-through at full load can need most of
        them, and a step cut off while it still progresses is work lost).
    path_rtol
        Tolerance of the intermediate steps (the last step uses ``rtol`` and the
        ``local_rtol`` of ``minimize_options``; intermediate steps skip the local test).
    external
        Optional ``external(s)`` forces at load ``s`` (for force-controlled paths).
    callback
        ``callback(s, result)`` after each converged step.
    preconditioner
        The first step's preconditioner (as :func:`lattice.solve.minimize` takes it); each later
        step starts from the hierarchy the step before it used.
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
        if 1.0 - s_new < _SNAP_TO_END * ds:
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
            if res.iterations <= _EASY_STEP_ITERATIONS:
                ds *= grow
        else:
            failed.append(s_new)
            ds = 0.5 * (s_new - s_done)
            if ds < min_step:
                return ContinuationResult(
                    STATUS_MESSAGES[CONTINUATION_FAILED] + f" at load {s_new:.4g}: {res.message}", False,
                    CONTINUATION_FAILED, res, tuple(loads), tuple(iters), tuple(failed), time.perf_counter() - t0,
                    cg_total, amg_total, parts)
    return ContinuationResult(last.message, last.success, last.status, last, tuple(loads), tuple(iters),
                              tuple(failed), time.perf_counter() - t0, cg_total, amg_total, parts)
