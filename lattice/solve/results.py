"""What the minimiser returns: the status codes, the per-iteration progress and the results of
:func:`lattice.solve.minimize` and :func:`lattice.solve.continuation`.

The status codes and their messages are written into result files: their values never change.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["CONVERGED", "MAX_ITER", "NO_STEP", "STALLED", "INVALID_START", "CONTINUATION_FAILED",
           "STATUS_MESSAGES", "IterationInfo", "MinimizeResult", "ContinuationResult"]

# ---------------------------------------------------------------------------- status
CONVERGED, MAX_ITER, NO_STEP, STALLED, INVALID_START, CONTINUATION_FAILED = 0, 1, 2, 3, 4, 5

#: status code -> message, in the manner of scipy.optimize
STATUS_MESSAGES: dict[int, str] = {
    CONVERGED: "converged: largest free-node force below tolerance",
    MAX_ITER: "maximum number of Newton iterations reached",
    # the PSD line search or the trust region found no step (the message names the cause)
    NO_STEP: "line search found no acceptable step",
    STALLED: "stalled: the residual stopped decreasing (float64 noise floor?)",
    INVALID_START: "the initial configuration is outside the spring law's domain (or overflows)",
    CONTINUATION_FAILED: "load continuation failed: step size fell below its minimum",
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
    """Outcome of :func:`lattice.solve.minimize` (fields in the manner of
    ``scipy.optimize.OptimizeResult``)."""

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
    #: nodes moved one at a time off a saddle of their own bonds
    #: (:func:`lattice.solve.steps.relax_nodes`)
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


@dataclass(frozen=True, repr=False)
class ContinuationResult:
    """Outcome of :func:`lattice.solve.continuation`: the final minimisation and the load path taken."""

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
