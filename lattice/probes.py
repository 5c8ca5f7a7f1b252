"""Point-force probes: linear stiffness by linear response, finite-displacement checks,
and nonlinear force-displacement curves with their differential stiffness k_nl(F).

Linear response: a force ``F e`` on node ``i`` of a network in equilibrium displaces it by
``u = F e . H^-1 e`` (``H`` the true Hessian over the free nodes), so ``k = 1 / (e . H^-1 e)``:
one sparse factorisation for all probes (:mod:`lattice.direct`), or one AMG hierarchy and one
CG solve per probe. Nonlinear probes walk up a list of forces and retry a failed step
(:mod:`lattice.paths`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline

from nsim_theory.errors import ConvergenceError, DomainError

from .direct import DirectSolveUnavailable, Factorization, FactorizationPreconditioner, backends, factorize
from .energy import SpringEnergy
from .linalg import AMGPreconditioner, pcg
from .paths import robust_step
from .solver import MinimizeResult, minimize

__all__ = ["LinearStiffness", "linear_stiffness", "FiniteProbe", "finite_displacement_stiffness",
           "ForceDisplacementCurve", "force_displacement_curve", "directions_to_center", "Coverage",
           "CoveringCurve", "covering_curve", "coverage"]

_DIRECT_MAX_DOF = 6000
#: ``linear_stiffness(method="auto")`` solves at most this many probes of a large system by AMG-CG
#: rather than factorising: one probe at R = 25.5 costs 3.7 s CPU against PARDISO's 70 s (the
#: factorisation pays from ~30 probes there, ~12 at R = 12; docs/lattice.md)
CG_MAX_PROBES = 4


@dataclass(frozen=True, repr=False)
class LinearStiffness:
    """Linear stiffness ``k = 1/(e . H^-1 e)`` at each probed node.

    ``method``: ``"pardiso"`` or ``"splu"`` (one factorisation, all probes as right-hand sides
    of one solve) or ``"amg-cg"`` (one AMG hierarchy, one CG solve per probe); ``note`` says
    why a direct solve was not used where it was not asked against; ``factorization`` is kept
    for reuse (:func:`finite_displacement_stiffness`), ``None`` for AMG-CG.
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
                     method: str = "auto", rtol: float = 1e-10, maxiter: int = 2000,
                     keep_factorization: bool = False) -> LinearStiffness:
    """Linear stiffness at ``nodes`` along ``directions`` (default: towards the centre).

    ``x`` must be an equilibrium; ``energy`` a :class:`SpringEnergy` or a
    :class:`~lattice.bodies.BodyEnergy` (the body's six dofs are rows of the same matrix).
    ``method``:

    * ``"direct"``: one sparse factorisation of the true Hessian (:mod:`lattice.direct`: MKL
      PARDISO if installed, else SuperLU), every probe a right-hand side of one solve;
    * ``"amg"``: one AMG hierarchy, one CG solve per probe (``rtol``, ``maxiter``);
    * ``"auto"``: up to a few thousand unknowns a factorisation; above, AMG-CG for at most
      :data:`CG_MAX_PROBES` probes (falling back to a factorisation if CG fails), else PARDISO
      when installed and its factorisation fits in memory, else AMG-CG (``note`` says why). One
      probe at rest at R = 25.5 (261k unknowns): AMG-CG 3.7 s CPU, PARDISO 70 s, k equal to 1e-14.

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
    nodes = _check_nodes(nodes, fixed)
    dirs = _directions(x, nodes, directions)
    pattern = energy.pattern(~fixed)
    h = pattern.fill(energy.bond_blocks(x))
    ndof = h.shape[0]
    timings = {"assemble_s": time.perf_counter() - t0}
    fidx = pattern.free_index[nodes]
    note = ""
    cg_error = None
    if (method == "auto" and ndof > _DIRECT_MAX_DOF and len(nodes) <= CG_MAX_PROBES
            and not keep_factorization):
        try:
            return _amg_cg_stiffness(energy, x, pattern, h, nodes, dirs, fidx, rtol, maxiter, t0, timings,
                                     f"AMG-CG: {len(nodes)} probe(s) <= CG_MAX_PROBES = {CG_MAX_PROBES}")
        except ConvergenceError as exc:          # a factorisation, where there is one, gives its own verdict
            cg_error = exc
            note = f"factorisation after AMG-CG failed ({exc})"
    if method != "amg":
        have = backends()
        if method == "auto" and "pardiso" not in have and ndof > _DIRECT_MAX_DOF:
            if cg_error is not None:
                raise cg_error
            note = (f"AMG-CG: PARDISO (pypardiso) is not installed and SuperLU is kept to <= {_DIRECT_MAX_DOF} "
                    "unknowns")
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


def _amg_cg_stiffness(energy, x, pattern, h, nodes, dirs, fidx, rtol, maxiter, t0, timings, note) -> LinearStiffness:
    """One AMG hierarchy (of the Hessian's positive semidefinite part), one CG solve per probe."""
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
    timings["solve_s"] = time.perf_counter() - t1
    timings = {k: round(v, 4) for k, v in timings.items()}
    return LinearStiffness(nodes, dirs, ks, "amg-cg", cg_total, time.perf_counter() - t0, note, timings)


@dataclass(frozen=True, repr=False)
class FiniteProbe:
    """Stiffness from an actual minimisation under a point force: ``k = F / (u . e)``.

    ``path``: how the minimum was reached (see :mod:`lattice.paths`; ``"failed"``: no path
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
    (:func:`lattice.paths.robust_step`); ``path`` says which ran, ``attempts`` what each cost.
    """
    fixed = np.asarray(fixed, dtype=bool)
    nodes = _check_nodes([node], fixed)
    e = _directions(x, nodes, direction)[0]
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


@dataclass(frozen=True)
class Coverage:
    """How much of a set of probe stiffnesses a reference curve's ``k_nl`` range covers.

    NSIM can only answer for a probe whose ``k_lin`` lies inside ``[k_min, k_max]`` of the
    reference curve: ``below`` counts probes softer than it (k_lin < k0 territory), ``above``
    those stiffer than its largest force reaches.
    """

    k_min: float
    k_max: float
    probes: int
    inside: int
    below: int
    above: int

    @property
    def fraction(self) -> float:
        """Fraction of probes inside the range (1.0 for no probes)."""
        return self.inside / self.probes if self.probes else 1.0

    def summary(self) -> dict:
        return {"k_min": self.k_min, "k_max": self.k_max, "probes": self.probes, "inside": self.inside,
                "below": self.below, "above": self.above, "fraction": self.fraction}


def coverage(k_nl, k_lin) -> Coverage:
    """How many probe stiffnesses ``k_lin`` lie inside ``[min, max]`` of a reference ``k_nl``
    (any reference: one curve, or an average over realisations); NaNs are ignored."""
    kn = np.asarray(k_nl, dtype=float).ravel()
    kn = kn[np.isfinite(kn)]
    k = np.asarray(k_lin, dtype=float).ravel()
    k = k[np.isfinite(k)]
    if not kn.size:
        return Coverage(np.nan, np.nan, len(k), 0, 0, len(k))
    lo, hi = float(kn.min()), float(kn.max())
    below, above = int((k < lo).sum()), int((k > hi).sum())
    return Coverage(lo, hi, len(k), len(k) - below - above, below, above)


@dataclass(frozen=True, repr=False)
class ForceDisplacementCurve:
    """Displacement of a probe node along ``direction`` under increasing point forces, and
    ``k_nl(F) = dF/du`` from a cubic spline of log F against log u (SI §2).

    Per force: whether it converged (``success``), how (``path``: ``"direct"`` from the previous
    force's minimum, ``"substeps"`` with the increment halved, ``"rest"`` ramped from the rest
    state, ``"failed"``), the minimum reached (``displacements``, ``energies``) and, where a retry
    also let a second path converge (``cross_check``), that path's displacement and energy
    (``alternate_displacements``, ``alternate_energies``, NaN otherwise) and whether the two
    displacements differ (``path_dependent``: the landscape is non-convex, the curve keeps the
    quasi-static continuation's minimum).
    """

    node: int
    direction: np.ndarray
    forces: np.ndarray
    displacements: np.ndarray
    success: np.ndarray                 # per force: did a minimisation converge
    k_nl: np.ndarray                    # dF/du at each force (NaN where not available, see flags)
    k_nl_valid: np.ndarray              # converged and u increasing: the spline's points
    wall_s: float
    path: tuple = ()                    # per force, one of lattice.paths.PATHS
    energies: np.ndarray | None = None
    iterations: np.ndarray | None = None   # Newton iterations per force, all attempts
    alternate_displacements: np.ndarray | None = None
    path_dependent: np.ndarray | None = None
    attempts: tuple = ()                # per force, the attempts of lattice.paths.robust_step
    alternate_energies: np.ndarray | None = None

    @property
    def k_range(self) -> tuple[float, float]:
        """Smallest and largest valid k_nl (NaN, NaN when the curve has too few points)."""
        k = self.k_nl[self.k_nl_valid]
        return (float(k.min()), float(k.max())) if k.size else (np.nan, np.nan)

    def coverage(self, k_lin) -> Coverage:
        """The fraction of probe stiffnesses ``k_lin`` inside this curve's k_nl range."""
        return coverage(self.k_nl[self.k_nl_valid], k_lin)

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

    def summary(self) -> dict:
        """Plain numbers for logs and JSON."""
        lo, hi = self.k_range
        return {"node": self.node, "direction": [float(v) for v in self.direction],
                "forces": [float(v) for v in self.forces],
                "displacements": [None if not np.isfinite(v) else float(v) for v in self.displacements],
                "k_nl": [None if not np.isfinite(v) else float(v) for v in self.k_nl],
                "success": [bool(v) for v in self.success], "path": list(self.path),
                "path_dependent": [bool(v) for v in self.path_dependent] if self.path_dependent is not None
                else None,
                "alternate_displacements": None if self.alternate_displacements is None else
                [None if not np.isfinite(v) else float(v) for v in self.alternate_displacements],
                "energies": None if self.energies is None else
                [None if not np.isfinite(v) else float(v) for v in self.energies],
                "alternate_energies": None if self.alternate_energies is None else
                [None if not np.isfinite(v) else float(v) for v in self.alternate_energies], "converged": int(self.success.sum()), "k_min": lo, "k_max": hi,
                "retries": [{"force": float(self.forces[k]), "attempts": list(a)}
                            for k, a in enumerate(self.attempts) if len(a) > 1],
                "wall_s": round(self.wall_s, 3)}

    def __repr__(self) -> str:
        lo, hi = self.k_range
        return (f"ForceDisplacementCurve(node={self.node}, forces={len(self.forces)}, "
                f"converged={int(self.success.sum())}, k_nl=[{lo:.4g} .. {hi:.4g}], wall_s={self.wall_s:.2f})")


def _check_forces(forces) -> np.ndarray:
    forces = np.logspace(-2, 5, 22) if forces is None else np.asarray(forces, dtype=float)
    if forces.ndim != 1 or len(forces) < 4 or not np.all(np.diff(forces) > 0) or not forces[0] > 0 \
            or not np.all(np.isfinite(forces)):
        raise DomainError("forces must be at least 4 increasing positive finite values")
    return forces


#: Newton iterations per attempt along a force-displacement curve (the direct step, each
#: sub-step). Measured at R = 25.5, L_f = 10, seed 1000 (docs/nsim3d.md, "The reference curve's
#: cost, force by force"): the snap-through steps to F = 1e4 and 1e5 converge directly in 120
#: and 154 iterations (70 and 127 s CPU); with 100 they failed, and the retries cost 252 s
#: (1e4, converged) and 1,153 s (1e5, every path failed). Steps that make no progress end
#: earlier by the minimiser's own tests (stall, trust region shrunk to nothing).
CURVE_MAX_ITER = 400


def _holdable_force(energy, node: int) -> tuple[float, int]:
    """(the largest load the node's own bonds can balance, their number z): z * max(sup f,
    sup -f) when the law's force is bounded both ways (tanh, x/(1+|x|)), else inf. A larger
    point force has no equilibrium, so minimising towards one only burns the iteration budget
    of every retry (a tanh reference ran for minutes per force)."""
    bonds = energy.network.bonds
    z = int(np.count_nonzero((bonds[:, 0] == node) | (bonds[:, 1] == node)))
    law = getattr(energy, "law", None)
    if law is None or z == 0 or not math.isfinite(law.sigma_max) or not math.isfinite(law.compression_max):
        return math.inf, z
    return z * max(law.sigma_max, law.compression_max), z


def _row(force: float, success: bool, path: str, iterations: int, attempts: tuple) -> dict:
    """One force of a :class:`_Tracer`, its displacements and energies not yet known."""
    return {"force": force, "success": success, "path": path, "iterations": iterations, "attempts": attempts,
            "u": np.nan, "energy": np.nan, "u_alt": np.nan, "energy_alt": np.nan, "dependent": False}


class _Tracer:
    """Walks a probe node up a list of forces with :func:`lattice.paths.robust_step` and keeps,
    per force, what each step reached; :meth:`curve` assembles the result."""

    def __init__(self, energy, x, fixed, node, e, *, rtol, retry, cross_check, max_iter=CURVE_MAX_ITER,
                 path_tol=1e-5, precondition="amg"):
        self.energy, self.x, self.fixed, self.node, self.e = energy, np.asarray(x, float), fixed, node, e
        self.rtol, self.retry, self.cross_check, self.path_tol = rtol, retry, cross_check, path_tol
        self.max_iter = max_iter
        self.options = {}
        if precondition == "factorization":
            fac = factorize(energy.pattern(~fixed).fill(energy.bond_blocks(self.x)))
            self.options["preconditioner"] = FactorizationPreconditioner(fac)
        elif precondition == "amg":
            # one hierarchy walks up the forces, refreshed only when CG slows (minimize's
            # "on-growth"): the weak forces' matrices hardly differ, and a setup plus a refresh
            # per Newton step were half of each step (docs/nsim3d.md, "Weak forces without AMG setups")
            self.options["amg_refresh"] = "on-growth"
        else:
            raise DomainError(f"precondition must be 'amg' or 'factorization', got {precondition!r}")
        self.state, self.f_done = self.x, 0.0
        self.rows: list[dict] = []
        self.t0 = time.perf_counter()
        self.hold, self.bonds_at_node = _holdable_force(energy, node)

    def problem(self, f: float):
        ext = np.zeros_like(self.x)
        ext[self.node] = f * self.e
        return self.x, ext

    def displacement(self, positions) -> float:
        return float((positions[self.node] - self.x[self.node]) @ self.e)

    def run(self, forces) -> None:
        for f in forces:
            f = float(f)
            if f > self.hold:                   # no equilibrium exists: nothing to minimise towards
                msg = (f"no equilibrium: F = {f:g} exceeds the {self.bonds_at_node} bonds' largest force "
                       f"{self.hold / self.bonds_at_node:g} x {self.bonds_at_node} = {self.hold:g} at node {self.node}")
                self.rows.append(_row(f, False, "failed", 0, ({"path": "skipped", "success": False, "iterations": 0,
                                                              "wall_s": 0.0, "message": msg},)))
                continue
            if self.retry:
                step = robust_step(self.energy, self.fixed, self.problem, f, start=self.state,
                                   load_from=self.f_done, rest=self.x, rest_load=0.0, rtol=self.rtol,
                                   atol=lambda s: self.rtol * s, cross_check=self.cross_check,
                                   max_iter=self.max_iter, **self.options)
                res, path, attempts, alt = step.result, step.path, step.attempts, step.alternate
                iters = step.iterations
            else:
                res = minimize(self.energy, self.state, self.fixed, external=self.problem(f)[1],
                               rtol=self.rtol, atol=self.rtol * f, max_iter=self.max_iter, **self.options)
                path = "direct" if res.success else "failed"
                attempts = ({"path": "direct", "success": bool(res.success), "iterations": res.iterations,
                             "wall_s": round(res.wall_s, 3), "message": res.message},)
                alt, iters = None, res.iterations
            row = _row(f, bool(res.success), path, int(iters), attempts)
            if res.success:
                row["u"], row["energy"] = self.displacement(res.positions), float(res.energy)
                if alt is not None:
                    row["u_alt"], row["energy_alt"] = self.displacement(alt.positions), float(alt.energy)
                    scale = max(abs(row["u"]), abs(row["u_alt"]), 1e-300)
                    row["dependent"] = abs(row["u_alt"] - row["u"]) > self.path_tol * scale
                self.state, self.f_done = np.array(res.positions), f
            if "amg_refresh" in self.options:          # hand the hierarchy on; after a failure, a fresh one
                self.options["preconditioner"] = res.preconditioner if res.success else None
            self.rows.append(row)

    def curve(self) -> "ForceDisplacementCurve":
        rows = self.rows
        forces = np.array([r["force"] for r in rows])
        disp = np.array([r["u"] for r in rows])
        ok = np.array([r["success"] for r in rows], dtype=bool)
        valid = np.zeros(len(rows), dtype=bool)
        prev_u = None
        for k in range(len(rows)):
            if ok[k] and disp[k] > 0 and (prev_u is None or disp[k] > prev_u):
                valid[k] = True
                prev_u = disp[k]
        k_nl = np.full(len(rows), np.nan)
        if valid.sum() >= 4:
            lu, lf = np.log(disp[valid]), np.log(forces[valid])
            k_nl[valid] = forces[valid] / disp[valid] * CubicSpline(lu, lf)(lu, 1)
        else:
            valid[:] = False
        return ForceDisplacementCurve(
            int(self.node), self.e, forces, disp, ok, k_nl, valid, time.perf_counter() - self.t0,
            tuple(r["path"] for r in rows), np.array([r["energy"] for r in rows]),
            np.array([r["iterations"] for r in rows]), np.array([r["u_alt"] for r in rows]),
            np.array([r["dependent"] for r in rows], dtype=bool), tuple(r["attempts"] for r in rows),
            np.array([r["energy_alt"] for r in rows]))


def force_displacement_curve(energy: SpringEnergy, x: np.ndarray, fixed: np.ndarray, node: int,
                             direction=None, *, forces=None, rtol: float = 1e-8, retry: bool = True,
                             cross_check: bool | str = True, max_iter: int = CURVE_MAX_ITER,
                             precondition: str = "amg") -> ForceDisplacementCurve:
    """Minimise under point forces ``forces`` (default 22 log steps from 1e-2 to 1e5, SI §2),
    each step starting from the previous force's minimum (quasi-static continuation).

    A failed step is retried (``retry``, see :func:`lattice.paths.robust_step`) with the force
    increment halved from the last minimum, then ramped from rest; a force that still fails is
    recorded (``success`` False, ``path`` "failed") and the next force continues from the last
    minimum. ``cross_check``: where a retry was needed (``True``), or at every force (``"all"``),
    the path not taken (the ramp from rest, for a direct step) is run too and a different
    displacement is flagged in ``path_dependent``. ``max_iter``: Newton iterations per attempt
    (and per sub-step; see :data:`CURVE_MAX_ITER`). ``precondition="factorization"`` factorises
    the Hessian at rest once and preconditions every Newton step's CG with it (measured in
    docs/lattice.md: it does not pay at the default forces); ``"amg"`` (default) hands one AMG
    hierarchy from force to force, refreshed or rebuilt only when CG slows.
    """
    t0 = time.perf_counter()
    fixed = np.asarray(fixed, dtype=bool)
    nodes = _check_nodes([node], fixed)
    e = _directions(x, nodes, direction)[0]
    forces = _check_forces(forces)
    tracer = _Tracer(energy, x, fixed, int(node), e, rtol=rtol, retry=retry, cross_check=cross_check,
                     max_iter=max_iter, precondition=precondition)
    tracer.t0 = t0
    tracer.run(forces)
    return tracer.curve()


@dataclass(frozen=True, repr=False)
class CoveringCurve:
    """A reference force-displacement curve extended until it covers a requested stiffness.

    ``target``: the stiffness asked for; ``reached``: whether the curve's largest k_nl is at
    least ``target``; ``message`` says why not (largest force allowed reached, steps failing);
    ``coverage``: the fraction of the probes' k_lin inside the curve's k_nl range (``None``
    when no probe stiffnesses were given); ``extensions``: forces added beyond ``forces``.
    """

    curve: ForceDisplacementCurve
    target: float | None
    reached: bool
    message: str
    coverage: Coverage | None
    extensions: int

    def summary(self) -> dict:
        return {"target": self.target, "reached": self.reached, "message": self.message,
                "extensions": self.extensions, "max_force": float(self.curve.forces[-1]),
                "coverage": None if self.coverage is None else self.coverage.summary(),
                "curve": self.curve.summary()}

    def __repr__(self) -> str:
        cov = "" if self.coverage is None else f", coverage={self.coverage.fraction:.3f}"
        return (f"CoveringCurve(target={self.target}, reached={self.reached}, extensions={self.extensions}"
                f"{cov}, curve={self.curve!r})")


def covering_curve(energy: SpringEnergy, x: np.ndarray, fixed: np.ndarray, node: int, direction=None, *,
                   cover=None, forces=None, max_force: float = 1e9, rtol: float = 1e-8) -> CoveringCurve:
    """The reference curve NSIM inverts, extended until it covers the stiffness asked for.

    Parameters
    ----------
    energy, x, fixed, node, direction
        As for :func:`force_displacement_curve` (``x`` the unstressed equilibrium).
    cover
        The probes' ``k_lin`` (an array: the curve must reach their largest one, and the result
        reports the fraction inside its k_nl range) or one stiffness to reach; ``None``: no
        extension.
    forces
        The forces to start with (default ``logspace(-2, 5, 22)``).
    max_force
        The largest force the extension may use; beyond it the result says it cannot reach.
    rtol
        Relative residual of each minimisation.

    Notes
    -----
    Forces are added beyond the last one with the same log spacing while the largest valid
    k_nl is below the target; the extension stops, with a message, when ``max_force`` is
    reached or two added forces in a row fail to converge.
    """
    t0 = time.perf_counter()
    fixed = np.asarray(fixed, dtype=bool)
    nodes = _check_nodes([node], fixed)
    e = _directions(x, nodes, direction)[0]
    forces = _check_forces(forces)
    k_cover = None if cover is None else np.asarray(cover, dtype=float).ravel()
    if k_cover is not None and not np.any(np.isfinite(k_cover)):
        raise DomainError("cover holds no finite stiffness")
    target = None if k_cover is None else float(np.nanmax(k_cover))
    if not max_force >= forces[-1]:
        raise DomainError(f"max_force {max_force:g} is below the largest force {forces[-1]:g}")
    tracer = _Tracer(energy, x, fixed, int(node), e, rtol=rtol, retry=True, cross_check=True)
    tracer.t0 = t0
    tracer.run(forces)
    curve = tracer.curve()
    ratio = float(forces[-1] / forces[-2])
    added, fails = 0, 0
    message = "no target: curve not extended" if target is None else ""
    while target is not None and not curve.k_range[1] >= target:
        nxt = tracer.rows[-1]["force"] * ratio
        if nxt > max_force * (1 + 1e-12):
            message = (f"cannot reach k = {target:.4g}: the largest force allowed ({max_force:g}) gives "
                       f"k_nl up to {curve.k_range[1]:.4g}")
            break
        tracer.run([nxt])
        added += 1
        fails = 0 if tracer.rows[-1]["success"] else fails + 1
        curve = tracer.curve()
        if fails >= 2:
            message = (f"cannot reach k = {target:.4g}: two forces in a row failed to converge (last "
                       f"{nxt:.4g}); k_nl reaches {curve.k_range[1]:.4g}")
            break
    reached = target is not None and bool(curve.k_range[1] >= target)
    if reached:
        message = f"k_nl reaches {curve.k_range[1]:.4g} >= target {target:.4g}" + \
                  (f" after {added} added force(s)" if added else "")
    cov = None if cover is None or np.ndim(cover) == 0 else curve.coverage(k_cover)
    return CoveringCurve(curve, target, reached, message, cov, added)
