"""Point-force probes: linear stiffness by linear response, finite-displacement checks,
and nonlinear force-displacement curves with their differential stiffness k_nl(F).

Linear response: a force ``F e`` on node ``i`` of a network in equilibrium displaces it by
``u = F e . H^-1 e`` (``H`` the true Hessian over the free nodes), so ``k = 1 / (e . H^-1 e)``:
one linear solve per probe, the factorisation or AMG hierarchy built once for all probes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sps
from scipy.interpolate import CubicSpline
from scipy.sparse.linalg import splu

from nsim_theory.errors import ConvergenceError, DomainError

from .energy import SpringEnergy
from .linalg import AMGPreconditioner, pcg
from .solver import MinimizeResult, minimize

__all__ = ["LinearStiffness", "linear_stiffness", "FiniteProbe", "finite_displacement_stiffness",
           "ForceDisplacementCurve", "force_displacement_curve", "directions_to_center"]

_DIRECT_MAX_DOF = 6000


@dataclass(frozen=True, repr=False)
class LinearStiffness:
    """Linear stiffness ``k = 1/(e . H^-1 e)`` at each probed node."""

    nodes: np.ndarray
    directions: np.ndarray
    k: np.ndarray
    method: str                 # "direct" (LU, reused) or "amg-cg"
    cg_iterations: int
    wall_s: float

    def __repr__(self) -> str:
        return (f"LinearStiffness(probes={len(self.nodes)}, method={self.method!r}, "
                f"k=[{self.k.min():.4g} .. {self.k.max():.4g}], wall_s={self.wall_s:.2f})")


def directions_to_center(positions: np.ndarray, nodes: np.ndarray, center=None) -> np.ndarray:
    """Unit vectors from each node towards ``center`` (the origin by default), as in SI §2;
    a node at the centre gets the (111) direction."""
    c = np.zeros(3) if center is None else np.asarray(center, dtype=float)
    d = c - positions[nodes]
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(norm > 1e-12, d / np.where(norm > 0, norm, 1.0), np.full(3, 1 / np.sqrt(3.0)))
    return d


def _directions(positions, nodes, directions) -> np.ndarray:
    if directions is None:
        return directions_to_center(positions, nodes)
    d = np.asarray(directions, dtype=float)
    if d.shape == (3,):
        d = np.broadcast_to(d, (len(nodes), 3))
    if d.shape != (len(nodes), 3):
        raise DomainError(f"directions must be one 3-vector or one per node ({len(nodes)}, 3)")
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    if not np.all(norm > 0):
        raise DomainError("probe directions must be nonzero")
    return d / norm


def _check_nodes(nodes, fixed: np.ndarray) -> np.ndarray:
    nodes = np.atleast_1d(np.asarray(nodes))
    if nodes.dtype.kind not in "iu" or nodes.ndim != 1:
        raise DomainError("probe nodes must be integer node indices")
    if np.any(nodes < 0) or np.any(nodes >= len(fixed)):
        raise DomainError(f"probe node index out of range [0, {len(fixed)})")
    if np.any(fixed[nodes]):
        raise DomainError("a probe node is fixed; probe free nodes only")
    return nodes


def linear_stiffness(energy: SpringEnergy, x: np.ndarray, fixed: np.ndarray, nodes, directions=None, *,
                     method: str = "auto", rtol: float = 1e-10, maxiter: int = 2000) -> LinearStiffness:
    """Linear stiffness at ``nodes`` along ``directions`` (default: towards the centre).

    ``x`` must be an equilibrium. ``method``: ``"direct"`` (one sparse LU, reused for
    every probe), ``"amg"`` (one AMG hierarchy, one CG solve per probe) or ``"auto"``
    (direct up to a few thousand unknowns). Raises :class:`ConvergenceError` if the true
    Hessian is not positive definite there (not a stable minimum) or CG does not converge.
    """
    t0 = time.perf_counter()
    fixed = np.asarray(fixed, dtype=bool)
    nodes = _check_nodes(nodes, fixed)
    dirs = _directions(x, nodes, directions)
    free = ~fixed
    pattern = energy.pattern(free)
    h = pattern.fill(energy.bond_blocks(x))
    ndof = h.shape[0]
    if method == "auto":
        method = "direct" if ndof <= _DIRECT_MAX_DOF else "amg"
    if method not in ("direct", "amg"):
        raise DomainError(f"method must be 'auto', 'direct' or 'amg', got {method!r}")
    fidx = pattern.free_index[nodes]
    ks = np.empty(len(nodes))
    cg_total = 0
    if method == "direct":
        lu = splu(sps.csc_matrix(h), permc_spec="MMD_AT_PLUS_A")
        for k, (f, e) in enumerate(zip(fidx, dirs)):
            rhs = np.zeros(ndof)
            rhs[3 * f:3 * f + 3] = e
            comp = float(e @ lu.solve(rhs)[3 * f:3 * f + 3])
            if not comp > 0:
                raise ConvergenceError(f"e.H^-1.e = {comp:.3e} <= 0 at node {nodes[k]}: the configuration "
                                       "is not a stable minimum (minimise it first)")
            ks[k] = 1.0 / comp
    else:
        prec = AMGPreconditioner(pattern.fill(energy.bond_blocks(x, psd=True)))
        for k, (f, e) in enumerate(zip(fidx, dirs)):
            rhs = np.zeros(ndof)
            rhs[3 * f:3 * f + 3] = e
            sol, info = pcg(h, rhs, prec.apply, rtol=rtol, maxiter=maxiter)
            cg_total += info.iterations
            if info.status == "negative_curvature":
                raise ConvergenceError(f"negative curvature at node {nodes[k]}: the configuration is not "
                                       "a stable minimum (minimise it first)")
            if info.status != "converged":
                raise ConvergenceError(f"CG did not reach rtol={rtol:g} for the probe at node {nodes[k]} "
                                       f"({info.iterations} iterations, residual {info.relative_residual:.2e})")
            ks[k] = 1.0 / float(e @ sol[3 * f:3 * f + 3])
    return LinearStiffness(nodes, dirs, ks, method, cg_total, time.perf_counter() - t0)


@dataclass(frozen=True, repr=False)
class FiniteProbe:
    """Stiffness from an actual minimisation under a point force: ``k = F / (u . e)``."""

    node: int
    direction: np.ndarray
    force: float
    displacement: float
    k: float
    result: MinimizeResult

    def __repr__(self) -> str:
        return (f"FiniteProbe(node={self.node}, force={self.force:.4g}, displacement={self.displacement:.4g}, "
                f"k={self.k:.6g}, success={self.result.success})")


def finite_displacement_stiffness(energy: SpringEnergy, x: np.ndarray, fixed: np.ndarray, node: int,
                                  direction=None, *, displacement: float = 1e-3,
                                  k_guess: float | None = None, rtol: float = 1e-10) -> FiniteProbe:
    """SI §2's probe: push ``node`` with a force sized to move it by about ``displacement``,
    re-minimise, and return ``F / u``. ``k_guess`` (default: linear response) sizes the force."""
    fixed = np.asarray(fixed, dtype=bool)
    nodes = _check_nodes([node], fixed)
    e = _directions(x, nodes, direction)[0]
    if k_guess is None:
        k_guess = float(linear_stiffness(energy, x, fixed, nodes, e[None]).k[0])
    force = k_guess * displacement
    ext = np.zeros_like(x)
    ext[node] = force * e
    res = minimize(energy, x, fixed, external=ext, rtol=rtol, atol=1e-10 * force)
    u = float((res.positions[node] - x[node]) @ e)
    return FiniteProbe(int(node), e, force, u, force / u if u != 0 else np.inf, res)


@dataclass(frozen=True, repr=False)
class ForceDisplacementCurve:
    """Displacement of a probe node along ``direction`` under increasing point forces, and
    ``k_nl(F) = dF/du`` from a cubic spline of log F against log u (SI §2)."""

    node: int
    direction: np.ndarray
    forces: np.ndarray
    displacements: np.ndarray
    success: np.ndarray                 # per force: did the minimisation converge
    k_nl: np.ndarray                    # dF/du at each force (NaN where not available, see flags)
    k_nl_valid: np.ndarray
    wall_s: float

    def stiffness(self, force) -> np.ndarray:
        """k_nl at any force inside the measured range (log-log spline)."""
        ok = self.k_nl_valid
        spline = CubicSpline(np.log(self.displacements[ok]), np.log(self.forces[ok]))
        f = np.asarray(force, dtype=float)
        if np.any(f < self.forces[ok].min()) or np.any(f > self.forces[ok].max()):
            raise DomainError("force outside the measured range of the curve")
        # invert log F(log u) by bisection-free root: sample finely and interpolate
        lu = np.linspace(np.log(self.displacements[ok]).min(), np.log(self.displacements[ok]).max(), 4000)
        lf = spline(lu)
        lu_f = np.interp(np.log(f), lf, lu)
        return np.exp(spline(lu_f)) / np.exp(lu_f) * spline(lu_f, 1)

    def __repr__(self) -> str:
        return (f"ForceDisplacementCurve(node={self.node}, forces={len(self.forces)}, "
                f"converged={int(self.success.sum())}, wall_s={self.wall_s:.2f})")


def force_displacement_curve(energy: SpringEnergy, x: np.ndarray, fixed: np.ndarray, node: int,
                             direction=None, *, forces=None, rtol: float = 1e-8) -> ForceDisplacementCurve:
    """Minimise under point forces ``forces`` (default 22 log steps from 1e-2 to 1e5, SI §2),
    each step starting from the previous solution (continuation)."""
    t0 = time.perf_counter()
    fixed = np.asarray(fixed, dtype=bool)
    nodes = _check_nodes([node], fixed)
    e = _directions(x, nodes, direction)[0]
    forces = np.logspace(-2, 5, 22) if forces is None else np.asarray(forces, dtype=float)
    if forces.ndim != 1 or len(forces) < 4 or not np.all(np.diff(forces) > 0) or not forces[0] > 0:
        raise DomainError("forces must be at least 4 increasing positive values")
    disp = np.full(len(forces), np.nan)
    ok = np.zeros(len(forces), dtype=bool)
    guess = np.array(x, dtype=float)
    prev_u = None
    for k, fval in enumerate(forces):
        ext = np.zeros_like(x)
        ext[node] = fval * e
        res = minimize(energy, guess, fixed, external=ext, rtol=rtol, atol=rtol * fval)
        if not res.success:
            break
        u = float((res.positions[node] - x[node]) @ e)
        disp[k], ok[k] = u, u > 0 and (prev_u is None or u > prev_u)
        prev_u = u
        guess = np.array(res.positions)
    valid = ok.copy()
    k_nl = np.full(len(forces), np.nan)
    if valid.sum() >= 4:
        lu, lf = np.log(disp[valid]), np.log(forces[valid])
        spline = CubicSpline(lu, lf)
        k_nl[valid] = forces[valid] / disp[valid] * spline(lu, 1)
    else:
        valid[:] = False
    return ForceDisplacementCurve(int(node), e, forces, disp, ok, k_nl, valid, time.perf_counter() - t0)
