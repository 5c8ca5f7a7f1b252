"""Linear solves for Newton steps and probes: AMG-preconditioned CG, optional CHOLMOD.

The conjugate-gradient loop is written out here (instead of ``scipy.sparse.linalg.cg``)
because a Newton step on the *true* Hessian must notice negative curvature and stop
(Steihaug truncation), which scipy's ``cg`` cannot report. The preconditioner is a
pyamg smoothed-aggregation hierarchy applied as one V-cycle; the cycle is run here from
``ml.levels`` rather than through ``ml.aspreconditioner()``, whose convergence
bookkeeping (a BLAS norm per call) costs more than the cycle itself on a loaded
machine. Inner products use numpy reductions, not BLAS, for the same reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyamg
import scipy.sparse as sps

__all__ = ["AMGPreconditioner", "CGInfo", "pcg", "rigid_body_modes", "cholmod_available"]


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.multiply(a, b).sum())


def rigid_body_modes(points: np.ndarray) -> np.ndarray:
    """The six rigid-body modes (3 translations, 3 rotations) of ``points`` as columns,
    node-major DOF order: the near-null space smoothed aggregation should preserve."""
    n = len(points)
    c = points - points.mean(axis=0)
    b = np.zeros((3 * n, 6))
    for k in range(3):
        b[k::3, k] = 1.0
    x, y, z = c[:, 0], c[:, 1], c[:, 2]
    b[0::3, 3], b[1::3, 3] = -y, x
    b[1::3, 4], b[2::3, 4] = -z, y
    b[0::3, 5], b[2::3, 5] = z, -x
    return b


class AMGPreconditioner:
    """One smoothed-aggregation V-cycle as an approximate inverse of an SPD matrix.

    Build once (the expensive part) and apply to many right-hand sides; a Newton loop
    keeps the hierarchy while CG still converges fast with it.
    """

    def __init__(self, matrix: sps.spmatrix, points: np.ndarray | None = None, *,
                 max_coarse: int = 500) -> None:
        a = matrix.tocsr() if not sps.isspmatrix_bsr(matrix) else matrix
        kwargs = {}
        if points is not None:
            kwargs["B"] = rigid_body_modes(points)
        # forward Gauss-Seidel before, backward after: a symmetric cycle at half the cost
        # of pyamg's default symmetric sweeps (measured: ~30 % less CG time here)
        kwargs.setdefault("presmoother", ("block_gauss_seidel", {"sweep": "forward"}) if sps.isspmatrix_bsr(a)
                          else ("gauss_seidel", {"sweep": "forward"}))
        kwargs.setdefault("postsmoother", ("block_gauss_seidel", {"sweep": "backward"}) if sps.isspmatrix_bsr(a)
                          else ("gauss_seidel", {"sweep": "backward"}))
        # sparse LU on the coarsest level: pyamg's default dense pinv (an SVD) costs seconds
        # when stiffness contrasts of 1e6 stall the aggregation at a few thousand unknowns
        kwargs.setdefault("coarse_solver", "splu")
        self.ml = pyamg.smoothed_aggregation_solver(a, max_coarse=max_coarse, **kwargs)
        self.levels = self.ml.levels
        self.shape = matrix.shape

    def apply(self, r: np.ndarray) -> np.ndarray:
        if len(self.levels) == 1:   # small enough for the coarse (direct) solver alone
            return np.asarray(self.ml.coarse_solver(self.levels[0].A, r)).ravel()
        x = np.zeros_like(r)
        self._cycle(0, x, r)
        return x

    def _cycle(self, lvl: int, x: np.ndarray, b: np.ndarray) -> None:
        level = self.levels[lvl]
        a = level.A
        level.presmoother(a, x, b)
        coarse_b = level.R @ (b - a @ x)
        if lvl == len(self.levels) - 2:
            coarse_x = np.asarray(self.ml.coarse_solver(self.levels[-1].A, coarse_b)).ravel()
        else:
            coarse_x = np.zeros_like(coarse_b)
            self._cycle(lvl + 1, coarse_x, coarse_b)
        x += level.P @ coarse_x
        level.postsmoother(a, x, b)


@dataclass(frozen=True)
class CGInfo:
    """How a CG solve ended: ``converged``, ``maxiter`` or ``negative_curvature``."""

    status: str
    iterations: int
    relative_residual: float


def pcg(a: sps.spmatrix, b: np.ndarray, precondition=None, *, rtol: float = 1e-6,
        maxiter: int = 500, stop_on_negative_curvature: bool = True) -> tuple[np.ndarray, CGInfo]:
    """Preconditioned CG for ``a x = b`` from ``x = 0``.

    With ``stop_on_negative_curvature`` the loop returns the current iterate as soon as a
    search direction ``p`` has ``p.a.p <= 0`` (the iterate so far is still a descent
    direction for the quadratic model), with status ``negative_curvature``.
    """
    x = np.zeros_like(b)
    r = b.copy()
    bnorm = np.sqrt(_dot(b, b))
    if bnorm == 0.0:
        return x, CGInfo("converged", 0, 0.0)
    z = precondition(r) if precondition is not None else r.copy()
    p = z.copy()
    rz = _dot(r, z)
    target = rtol * bnorm
    rnorm = bnorm
    for k in range(1, maxiter + 1):
        ap = a @ p
        curv = _dot(p, ap)
        if curv <= 0.0 or not np.isfinite(curv):
            if stop_on_negative_curvature:
                return x, CGInfo("negative_curvature", k - 1, rnorm / bnorm)
            return x, CGInfo("breakdown", k - 1, rnorm / bnorm)
        alpha = rz / curv
        x += alpha * p
        r -= alpha * ap
        rnorm = np.sqrt(_dot(r, r))
        if rnorm <= target:
            return x, CGInfo("converged", k, rnorm / bnorm)
        z = precondition(r) if precondition is not None else r
        rz_new = _dot(r, z)
        p *= rz_new / rz
        p += z
        rz = rz_new
    return x, CGInfo("maxiter", maxiter, rnorm / bnorm)


def cholmod_available() -> bool:
    """Whether scikit-sparse's CHOLMOD can be imported (an optional accelerator)."""
    try:
        import sksparse.cholmod  # noqa: F401
    except Exception:
        return False
    return True
