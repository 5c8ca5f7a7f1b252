"""A boundary that stands in for an unbounded linear exterior around a probe.

A probe node pushed by ``F e`` inside a ball whose shell is clamped at rest is too stiff by a
finite-size error ~1/R: the clamp stops the far field that an unbounded medium would carry. Here
the shell is instead held where the unbounded medium would put it,

    u_shell = F G_far(x_shell - x_probe) e = F U_shell,

with ``G_far`` a Green's function of the medium outside (:func:`lattice.network.green.fcc_green` of
the perfect lattice, or :func:`lattice.network.green.cubic_green` with the constants of a disordered
network, :func:`lattice.measure.elastic_constants.network_elastic_constants`). By equilibrium the
force the shell transmits equals the probe's force, so the monopole of the exterior is exact
and the error is left to the dipole order. The interior's linear response is then

    H_ii u_i = F (e_probe - H_ib U_b),      compliance c = e . u_probe / F,

``H`` the Hessian at rest split into the free (``i``) and prescribed (``b``) nodes.
:func:`exterior_probe` solves it once; its ``field`` (``U`` on the shell, the interior response
elsewhere) is the ``boundary_field`` of :func:`lattice.measure.force_displacement_curve`, whose
steps then hold the shell at ``X + F U`` and start the free nodes from the linear predictor.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sps

from nsim_theory.errors import ConvergenceError, DomainError

from ..network import SpringEnergy
from ..solve import AMGPreconditioner, DirectSolveUnavailable, factorize, pcg
from .stiffness import check_nodes, unit_directions

__all__ = ["ExteriorProbe", "unit_force_field", "exterior_probe", "solve_spd"]

GreenFunction = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True, repr=False)
class ExteriorProbe:
    """Linear response of a probe whose prescribed nodes follow an unbounded exterior.

    ``field`` ``(N, 3)``: displacement per unit probe force, the prescribed rows the exterior's
    ``U``, the free rows the interior's response to the probe and to that boundary;
    ``compliance = e . field[node]`` and ``k0 = 1 / compliance``; ``backend`` the solver used.
    """

    node: int
    direction: np.ndarray
    field: np.ndarray
    compliance: float
    backend: str
    wall_s: float

    @property
    def k0(self) -> float:
        return 1.0 / self.compliance

    def __repr__(self) -> str:
        return (f"ExteriorProbe(node={self.node}, k0={self.k0:.6g}, backend={self.backend!r}, "
                f"wall_s={self.wall_s:.2f})")


def unit_force_field(positions: np.ndarray, node: int, direction, green: GreenFunction, *,
                     rows: np.ndarray | None = None) -> np.ndarray:
    """``U[j] = G(x_j - x_node) e`` ``(N, 3)``: the displacement of an unbounded medium per unit
    force along ``e`` at ``node``, on the rows in the boolean mask ``rows`` (default all; other
    rows 0). ``green`` maps offsets ``(n, 3)`` to ``(n, 3, 3)``, e.g. ``partial(fcc_green, k=50.0)``
    or ``lambda d: cubic_green(d, constants)`` (singular at the node itself: leave it out of
    ``rows``)."""
    x = np.asarray(positions, dtype=float)
    e = unit_directions(x, np.array([node]), direction)[0]
    take = np.ones(len(x), dtype=bool) if rows is None else np.asarray(rows, dtype=bool)
    if take.shape != (len(x),):
        raise DomainError(f"rows must be a boolean mask of length {len(x)}")
    out = np.zeros_like(x)
    g = np.asarray(green(x[take] - x[node]), dtype=float)
    if g.shape != (int(take.sum()), 3, 3):
        raise DomainError(f"green must return (n, 3, 3) for n offsets, got {g.shape}")
    out[take] = g @ e
    return out


def solve_spd(matrix: sps.spmatrix, rhs: np.ndarray, *, rtol: float = 1e-12) -> tuple[np.ndarray, str]:
    """``matrix^-1 rhs`` for a symmetric positive definite sparse matrix (one or more right-hand
    sides as columns): one factorisation (:func:`lattice.solve.factorize`), or AMG-preconditioned
    CG per column to relative residual ``rtol`` when no factorisation fits. Returns the solution
    and the backend's name."""
    b = np.asarray(rhs, dtype=float)
    try:
        fac = factorize(matrix)
    except DirectSolveUnavailable:
        fac = None
    if fac is not None:
        try:
            return fac.solve(b), fac.backend
        finally:
            fac.close()
    prec = AMGPreconditioner(matrix)
    cols = b.reshape(b.shape[0], -1)
    out = np.empty_like(cols)
    for j in range(cols.shape[1]):
        out[:, j], info = pcg(matrix, np.ascontiguousarray(cols[:, j]), prec.apply, rtol=rtol, maxiter=5000)
        if info.status != "converged":
            raise ConvergenceError(f"CG ended {info.status} after {info.iterations} iterations "
                                   f"(relative residual {info.relative_residual:.2e})")
    return out.reshape(b.shape), "amg-cg"


def exterior_probe(energy: SpringEnergy, x: np.ndarray, fixed: np.ndarray, node: int, direction,
                   exterior: np.ndarray) -> ExteriorProbe:
    """The linear response of ``node`` pushed along ``direction`` while the ``fixed`` nodes move
    with the force as ``exterior`` ``(N, 3)`` says (its fixed rows: displacement per unit force,
    e.g. :func:`unit_force_field`): ``c = e . H_ii^-1 (e - H_ib U_b)``, one sparse solve.

    ``x`` must be an equilibrium (the rest state of the curve); ``H`` is the true Hessian there.
    With ``exterior`` zero on the fixed rows this is the clamped compliance ``e . H_ii^-1 e``."""
    t0 = time.perf_counter()
    x = np.asarray(x, dtype=float)
    fixed = np.asarray(fixed, dtype=bool)
    check_nodes([node], fixed)
    e = unit_directions(x, np.array([node]), direction)[0]
    u_ext = np.asarray(exterior, dtype=float)
    if u_ext.shape != x.shape:
        raise DomainError(f"exterior must have the shape of x {x.shape}, got {u_ext.shape}")
    if not np.all(np.isfinite(u_ext[fixed])):
        raise DomainError("exterior must be finite on the fixed rows")
    free = ~fixed
    n = len(x)
    full = energy.hessian(x, np.ones(n, dtype=bool)).tocsr()
    dof_free = (3 * np.flatnonzero(free)[:, None] + np.arange(3)).ravel()
    dof_fixed = (3 * np.flatnonzero(fixed)[:, None] + np.arange(3)).ravel()
    h_ii = full[dof_free][:, dof_free]
    h_ib = full[dof_free][:, dof_fixed]
    rhs = -(h_ib @ u_ext[fixed].ravel())
    k = int(np.flatnonzero(np.flatnonzero(free) == node)[0])
    rhs[3 * k:3 * k + 3] += e
    sol, backend = solve_spd(h_ii, rhs)
    field = np.zeros_like(x)
    field[fixed] = u_ext[fixed]
    field[free] = sol.reshape(-1, 3)
    c = float(field[node] @ e)
    if not c > 0:
        raise ConvergenceError(f"compliance {c:.3e} <= 0 at node {node}: the exterior or the state is not "
                               "a stable linear problem")
    return ExteriorProbe(int(node), e, field, c, backend, time.perf_counter() - t0)
