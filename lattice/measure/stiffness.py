"""Linear stiffness of a probe node: linear response, and a finite-displacement check.

A force ``F e`` on node ``i`` of a network in equilibrium displaces it by ``u = F e . H^-1 e``
(``H`` the true Hessian over the free nodes), so ``k = 1 / (e . H^-1 e)``: one sparse
factorisation for all probes (:mod:`lattice.solve.direct`), or one AMG hierarchy and one CG
solve per probe. :func:`finite_displacement_stiffness` checks it by a real, small force.
"""

from __future__ import annotations

import logging
import platform
import time
from dataclasses import dataclass, field

import numpy as np

from nsim_theory.errors import ConvergenceError, DomainError

from ..network import SpringEnergy
from ..solve import (AMGPreconditioner, DirectSolveUnavailable, Factorization, MinimizeResult, backends,
                     factorize, pcg, robust_step)

__all__ = ["PARDISO_INSTALL", "LinearStiffness", "linear_stiffness", "FiniteProbe", "finite_displacement_stiffness",
           "directions_to_center", "unit_directions", "check_nodes", "DIRECT_MAX_DOF", "CG_MAX_PROBES"]

#: ``linear_stiffness(method="auto")`` factorises systems up to this many unknowns whatever the
#: number of probes: below it a factorisation costs less than one AMG setup
DIRECT_MAX_DOF = 6000
#: ``linear_stiffness(method="auto")`` solves at most this many probes of a large system by AMG-CG
#: rather than factorising: one CG solve costs a small fraction of a factorisation, which pays
#: only from tens of probes on (docs/lattice.md)
CG_MAX_PROBES = 4

#: how to install the fast probe solver, where a wheel of MKL exists (x86-64 Linux and Windows)
PARDISO_INSTALL = "pip install pypardiso"

_log = logging.getLogger("lattice.install")
_ANNOUNCED: set[str] = set()


def _pardiso_missing(n_probes: int, ndof: int) -> str:
    """Why the probes run by AMG-CG, and what would make them fast, for a note and the warning."""
    machine = platform.machine().lower()
    if machine in ("x86_64", "amd64"):
        fix = f"one factorisation would serve them all: {PARDISO_INSTALL}"
    else:
        fix = f"MKL PARDISO has no wheel for {machine or 'this machine'}, so AMG-CG is the fastest solver here"
    return (f"MKL PARDISO (pypardiso) is not installed: {n_probes} probes of {ndof:,} unknowns run by "
            f"AMG-CG, one CG solve each; {fix}")


@dataclass(frozen=True, repr=False)
class LinearStiffness:
    """Linear stiffness ``k = 1/(e . H^-1 e)`` at each probed node.

    ``method``: ``"pardiso"`` or ``"splu"`` (one factorisation, all probes as right-hand sides
    of one solve) or ``"amg-cg"`` (one AMG hierarchy, one CG solve per probe); ``note`` says
    why a direct solve was not used where it was not asked against; ``fallback`` is set where a
    slower method ran only because the fast one is missing here: what ran, the time it was
    estimated to take, and how to install the fast one; ``factorization`` is kept for reuse
    (:func:`finite_displacement_stiffness`), ``None`` for AMG-CG.
    """

    nodes: np.ndarray
    directions: np.ndarray
    k: np.ndarray
    method: str
    cg_iterations: int
    wall_s: float
    note: str = ""
    timings: dict = field(default_factory=dict)
    factorization: Factorization | None = field(default=None, compare=False)
    fallback: str = ""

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


def unit_directions(positions, nodes, directions) -> np.ndarray:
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


def check_nodes(nodes, fixed: np.ndarray) -> np.ndarray:
    nodes = np.atleast_1d(np.asarray(nodes))
    if nodes.dtype.kind not in "iu" or nodes.ndim != 1:
        raise DomainError("probe nodes must be integer node indices")
    if np.any(nodes < 0) or np.any(nodes >= len(fixed)):
        raise DomainError(f"probe node index out of range [0, {len(fixed)})")
    if np.any(fixed[nodes]):
        raise DomainError("a probe node is fixed; probe free nodes only")
    return nodes


def linear_stiffness(energy: SpringEnergy, x: np.ndarray, fixed: np.ndarray, nodes, directions=None, *,
                     method: str = "auto", rtol: float = 1e-10, maxiter: int = 2000,
                     keep_factorization: bool = False) -> LinearStiffness:
    """Linear stiffness at ``nodes`` along ``directions`` (default: towards the centre).

    ``x`` must be an equilibrium; ``energy`` a :class:`SpringEnergy` or a
    :class:`~lattice.network.BodyEnergy` (the body's six dofs are rows of the same matrix).
    ``method``:

    * ``"direct"``: one sparse factorisation of the true Hessian (:mod:`lattice.solve.direct`: MKL
      PARDISO if installed, else SuperLU), every probe a right-hand side of one solve;
    * ``"amg"``: one AMG hierarchy, one CG solve per probe (``rtol``, ``maxiter``);
    * ``"auto"``: up to a few thousand unknowns a factorisation; above, AMG-CG for at most
      :data:`CG_MAX_PROBES` probes (falling back to a factorisation if CG fails), else PARDISO
      when installed and its factorisation fits in memory, else AMG-CG (``note`` says why). For a
      few probes of a large network one CG solve costs far less than a factorisation and gives
      the same k to rounding (docs/lattice.md).

    Raises :class:`ConvergenceError` if the true Hessian is not positive definite there (the
    direct solvers read the inertia of ``LDL^T``; CG meets negative curvature or a
    non-positive ``e.H^-1.e``) or CG does not converge. ``keep_factorization`` keeps the
    factorisation in the result for reuse (it holds memory until dropped; it implies a
    factorisation under ``"auto"``).
    """
    t0 = time.perf_counter()
    if method not in ("auto", "direct", "amg"):
        raise DomainError(f"method must be 'auto', 'direct' or 'amg', got {method!r}")
    fixed = np.asarray(fixed, dtype=bool)
    nodes = check_nodes(nodes, fixed)
    dirs = unit_directions(x, nodes, directions)
    pattern = energy.pattern(~fixed)
    h = pattern.fill(energy.bond_blocks(x))
    ndof = h.shape[0]
    timings = {"assemble_s": time.perf_counter() - t0}
    fidx = pattern.free_index[nodes]
    note = ""
    cg_error = None
    if (method == "auto" and ndof > DIRECT_MAX_DOF and len(nodes) <= CG_MAX_PROBES
            and not keep_factorization):
        try:
            return _amg_cg_stiffness(energy, x, pattern, h, nodes, dirs, fidx, rtol, maxiter, t0, timings,
                                     f"AMG-CG: {len(nodes)} probe(s) <= CG_MAX_PROBES = {CG_MAX_PROBES}")
        except ConvergenceError as exc:          # a factorisation, where there is one, gives its own verdict
            cg_error = exc
            note = f"factorisation after AMG-CG failed ({exc})"
    if method != "amg":
        have = backends()
        if method == "auto" and "pardiso" not in have and ndof > DIRECT_MAX_DOF:
            if cg_error is not None:
                raise cg_error
            note = (f"AMG-CG: PARDISO (pypardiso) is not installed and SuperLU is kept to <= {DIRECT_MAX_DOF} "
                    "unknowns")
            return _amg_cg_stiffness(energy, x, pattern, h, nodes, dirs, fidx, rtol, maxiter, t0, timings, note,
                                     fallback=_pardiso_missing(len(nodes), ndof))
        else:
            try:
                fac = factorize(h, probe_dofs=(3 * fidx[:, None] + np.arange(3)).ravel())
            except DirectSolveUnavailable as exc:
                if cg_error is not None:
                    raise cg_error from exc
                if method == "direct":
                    raise
                note = f"AMG-CG: {exc}"
            else:
                comp = fac.compliance(3 * fidx, dirs)
                if not np.all(comp > 0):       # cannot happen for a positive definite H: rounding guard
                    fac.close()
                    bad = int(np.argmin(comp))
                    raise ConvergenceError(f"e.H^-1.e = {comp[bad]:.3e} <= 0 at node {nodes[bad]}: the "
                                           "configuration is not a stable minimum (minimise it first)")
                timings = {k: round(v, 4) for k, v in {**timings, **fac.timings}.items()}
                if not keep_factorization:
                    fac.close()
                return LinearStiffness(nodes, dirs, 1.0 / comp, fac.backend, 0, time.perf_counter() - t0, note,
                                       timings, fac if keep_factorization else None)
    return _amg_cg_stiffness(energy, x, pattern, h, nodes, dirs, fidx, rtol, maxiter, t0, timings, note)


def _amg_cg_stiffness(energy, x, pattern, h, nodes, dirs, fidx, rtol, maxiter, t0, timings, note,
                      fallback: str = "") -> LinearStiffness:
    """One AMG hierarchy (of the Hessian's positive semidefinite part), one CG solve per probe.

    ``fallback``: why this slower route runs. After the first probe the whole run's time is
    estimated and added to it, and the first such fallback of the process is logged as a warning
    (logger ``lattice.install``)."""
    ndof = h.shape[0]
    ks = np.empty(len(nodes))
    cg_total = 0
    t1 = time.perf_counter()
    prec = AMGPreconditioner(pattern.fill(energy.bond_blocks(x, psd=True)))
    timings = dict(timings, amg_setup_s=time.perf_counter() - t1)
    t1 = time.perf_counter()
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
        comp = float(e @ sol[3 * f:3 * f + 3])
        if not comp > 0:
            raise ConvergenceError(f"e.H^-1.e = {comp:.3e} <= 0 at node {nodes[k]}: the configuration is not "
                                   "a stable minimum (minimise it first)")
        ks[k] = 1.0 / comp
        if fallback and k == 0:
            estimate = (time.perf_counter() - t0) + (time.perf_counter() - t1) * (len(nodes) - 1)
            fallback = f"{fallback} (about {estimate:.0f} s for these probes)"
            if fallback.split(":")[0] not in _ANNOUNCED:
                _ANNOUNCED.add(fallback.split(":")[0])
                _log.warning("lattice: %s", fallback)
    timings["solve_s"] = time.perf_counter() - t1
    timings = {k: round(v, 4) for k, v in timings.items()}
    return LinearStiffness(nodes, dirs, ks, "amg-cg", cg_total, time.perf_counter() - t0, note, timings,
                           fallback=fallback)


@dataclass(frozen=True, repr=False)
class FiniteProbe:
    """Stiffness from an actual minimisation under a point force: ``k = F / (u . e)``.

    ``path``: how the minimum was reached (see :mod:`lattice.solve.paths`; ``"failed"``: no path
    converged, and ``displacement`` and ``k`` are NaN); ``predicted``: whether the minimisation
    started from the linear response ``x + F H^-1 e`` of a factorisation; ``attempts``: what
    each path tried.
    """

    node: int
    direction: np.ndarray
    force: float
    displacement: float
    k: float
    result: MinimizeResult
    path: str = "direct"
    predicted: bool = False
    attempts: tuple = ()

    @property
    def success(self) -> bool:
        return bool(self.result.success)

    def __repr__(self) -> str:
        return (f"FiniteProbe(node={self.node}, force={self.force:.4g}, displacement={self.displacement:.4g}, "
                f"k={self.k:.6g}, success={self.result.success}, path={self.path!r})")


def finite_displacement_stiffness(energy: SpringEnergy, x: np.ndarray, fixed: np.ndarray, node: int,
                                  direction=None, *, displacement: float = 1e-3,
                                  k_guess: float | None = None, rtol: float = 1e-10,
                                  factorization: Factorization | None = None, max_iter: int = 100) -> FiniteProbe:
    """SI §2's probe: push ``node`` with a force sized to move it by about ``displacement``,
    re-minimise, and return ``F / u``.

    ``k_guess`` sizes the force; by default the linear response does, through a factorisation
    of the true Hessian at ``x`` (``factorization``, e.g. ``linear_stiffness(...,
    keep_factorization=True).factorization``, else one made here when a direct solver runs).
    With a factorisation the minimisation starts from the linear response ``x + F H^-1 e``
    (one more solve) instead of ``x``. A minimisation that fails (``max_iter`` Newton iterations
    per attempt) is retried with the force ramped in halved increments
    (:func:`lattice.solve.robust_step`); ``path`` says which ran, ``attempts`` what each cost.
    """
    fixed = np.asarray(fixed, dtype=bool)
    nodes = check_nodes([node], fixed)
    e = unit_directions(x, nodes, direction)[0]
    pattern = energy.pattern(~fixed)
    fac = factorization
    if fac is not None and fac.n != 3 * pattern.n_free:
        raise DomainError(f"the factorisation has {fac.n} unknowns, this problem {3 * pattern.n_free}")
    if k_guess is None:
        if fac is None:
            lin = linear_stiffness(energy, x, fixed, nodes, e[None], keep_factorization=True)
            fac = lin.factorization
            k_guess = float(lin.k[0])
        else:
            k_guess = 1.0 / float(fac.compliance(3 * pattern.free_index[nodes], e[None])[0])
    force = k_guess * displacement
    x = np.asarray(x, dtype=float)
    step = None
    if fac is not None:
        rhs = np.zeros(fac.n)
        f = int(pattern.free_index[node])
        rhs[3 * f:3 * f + 3] = e
        step = np.zeros_like(x)
        step[pattern.free] = fac.solve(rhs).reshape(-1, 3)

    def problem(s: float):
        ext = np.zeros_like(x)
        ext[node] = s * e
        return x, ext

    guess = None if step is None else (lambda state, s0, s1: state + (s1 - s0) * step)
    res = robust_step(energy, fixed, problem, force, start=x, load_from=0.0, guess=guess, rtol=rtol,
                      atol=1e-10 * force, max_iter=max_iter)
    # an unconverged state has no stiffness to report: NaN, with the attempts that failed
    u = float((res.positions[node] - x[node]) @ e) if res.success else np.nan
    k = (force / u if u != 0 else np.inf) if res.success else np.nan
    return FiniteProbe(int(node), e, force, u, k, res.result, res.path, step is not None, res.attempts)
