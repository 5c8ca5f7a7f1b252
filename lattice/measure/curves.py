"""Nonlinear probes: force-displacement curves, their differential stiffness k_nl(F), and the
coverage of a scene's linear stiffnesses by a reference curve.

A probe walks up a list of forces; a failed step is retried along other paths
(:func:`lattice.solve.robust_step`), and every force's outcome is kept.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from nsim_theory.errors import DomainError

from ..network import SpringEnergy
from ..solve import FactorizationPreconditioner, factorize, minimize, robust_step
from .stiffness import check_nodes, unit_directions

__all__ = ["DEFAULT_FORCES", "ForceDisplacementCurve", "force_displacement_curve", "CoveringCurve",
           "covering_curve", "Coverage", "coverage", "CURVE_MAX_ITER", "CurveTracer"]

#: SI §2: forces from 1e-2 to 1e5 in 22 logarithmic steps, the default of a probe's force curve
DEFAULT_FORCES = np.logspace(-2, 5, 22)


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
    path: tuple = ()                    # per force, one of lattice.solve.PATHS
    energies: np.ndarray | None = None
    iterations: np.ndarray | None = None   # Newton iterations per force, all attempts
    alternate_displacements: np.ndarray | None = None
    path_dependent: np.ndarray | None = None
    attempts: tuple = ()                # per force, the attempts of lattice.solve.robust_step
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
    forces = DEFAULT_FORCES if forces is None else np.asarray(forces, dtype=float)
    if forces.ndim != 1 or len(forces) < 4 or not np.all(np.diff(forces) > 0) or not forces[0] > 0 \
            or not np.all(np.isfinite(forces)):
        raise DomainError("forces must be at least 4 increasing positive finite values")
    return forces


#: Newton iterations per attempt along a force-displacement curve (the direct step and each
#: sub-step). Snap-through steps at the strongest forces converge directly only after well over a
#: hundred iterations, and a direct step is far cheaper than the retries a smaller cap forces
#: (docs/notes/nsim3d-runs.md, "The reference curve's cost, force by force"). Steps that make no progress
#: end earlier by the minimiser's own tests (stall, trust region shrunk to nothing).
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
    """One force of a :class:`CurveTracer`, its displacements and energies not yet known."""
    return {"force": force, "success": success, "path": path, "iterations": iterations, "attempts": attempts,
            "u": np.nan, "energy": np.nan, "u_alt": np.nan, "energy_alt": np.nan, "dependent": False}


class CurveTracer:
    """Walks a probe node up a list of forces with :func:`lattice.solve.robust_step` and keeps,
    per force, what each step reached; :meth:`curve` assembles the result.

    ``boundary_field`` ``(N, 3)``, when given, makes the boundary follow the force: at force ``F``
    the fixed rows are held at ``x + F U`` (e.g. :func:`lattice.measure.exterior.exterior_probe`'s
    field, an unbounded exterior), and a step from ``F1`` to ``F2`` starts the free nodes from the
    minimum at ``F1`` plus ``(F2 - F1) U``. Without it the fixed rows stay where ``x`` holds them."""

    def __init__(self, energy, x, fixed, node, e, *, rtol, retry, cross_check, max_iter=CURVE_MAX_ITER,
                 path_tol=1e-5, precondition="amg", boundary_field=None):
        self.energy, self.x, self.fixed, self.node, self.e = energy, np.asarray(x, float), fixed, node, e
        self.field = None
        if boundary_field is not None:
            self.field = np.asarray(boundary_field, dtype=float)
            if self.field.shape != self.x.shape or not np.all(np.isfinite(self.field)):
                raise DomainError(f"boundary_field must be finite with the shape of x {self.x.shape}")
        self.rtol, self.retry, self.cross_check, self.path_tol = rtol, retry, cross_check, path_tol
        self.max_iter = max_iter
        self.options = {}
        if precondition == "factorization":
            fac = factorize(energy.pattern(~fixed).fill(energy.bond_blocks(self.x)))
            self.options["preconditioner"] = FactorizationPreconditioner(fac)
        elif precondition == "amg":
            # one hierarchy walks up the forces, refreshed only when CG slows (minimize's
            # "on-growth"): the weak forces' matrices hardly differ, and a fresh setup per
            # Newton step would cost as much as the step's own solves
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
        return (self.x if self.field is None else self.x + f * self.field), ext

    def guess(self, state: np.ndarray, f_from: float, f_to: float) -> np.ndarray:
        """A first guess at ``f_to`` from a minimum at ``f_from``: the state moved by the boundary
        field's increment (every row; the fixed rows are then set by :meth:`problem`)."""
        return state + (f_to - f_from) * self.field

    def start(self, f: float) -> np.ndarray:
        """The state a minimisation at ``f`` starts from: the last minimum, moved along the
        boundary field when there is one."""
        if self.field is None:
            return self.state
        out = self.guess(self.state, self.f_done, f)
        out[self.fixed] = self.problem(f)[0][self.fixed]
        return out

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
                                   load_from=self.f_done, rest=self.x, rest_load=0.0,
                                   guess=None if self.field is None else self.guess, rtol=self.rtol,
                                   atol=lambda s: self.rtol * s, cross_check=self.cross_check,
                                   max_iter=self.max_iter, **self.options)
                res, path, attempts, alt = step.result, step.path, step.attempts, step.alternate
                iters = step.iterations
            else:
                res = minimize(self.energy, self.start(f), self.fixed, external=self.problem(f)[1],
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
                             precondition: str = "amg",
                             boundary_field: np.ndarray | None = None) -> ForceDisplacementCurve:
    """Minimise under point forces ``forces`` (default 22 log steps from 1e-2 to 1e5, SI §2),
    each step starting from the previous force's minimum (quasi-static continuation).

    A failed step is retried (``retry``, see :func:`lattice.solve.robust_step`) with the force
    increment halved from the last minimum, then ramped from rest; a force that still fails is
    recorded (``success`` False, ``path`` "failed") and the next force continues from the last
    minimum. ``cross_check``: where a retry was needed (``True``), or at every force (``"all"``),
    the path not taken (the ramp from rest, for a direct step) is run too and a different
    displacement is flagged in ``path_dependent``. ``max_iter``: Newton iterations per attempt
    (and per sub-step; see :data:`CURVE_MAX_ITER`). ``precondition="factorization"`` factorises
    the Hessian at rest once and preconditions every Newton step's CG with it (it does not pay at
    the default forces: docs/notes/lattice-runs.md); ``"amg"`` (default) hands one AMG
    hierarchy from force to force, refreshed or rebuilt only when CG slows. ``boundary_field``
    ``(N, 3)``: the fixed rows move with the force, held at ``x + F U`` (an unbounded exterior,
    :mod:`lattice.measure.exterior`; see :class:`CurveTracer`); default: held at ``x``.
    """
    t0 = time.perf_counter()
    fixed = np.asarray(fixed, dtype=bool)
    nodes = check_nodes([node], fixed)
    e = unit_directions(x, nodes, direction)[0]
    forces = _check_forces(forces)
    tracer = CurveTracer(energy, x, fixed, int(node), e, rtol=rtol, retry=retry, cross_check=cross_check,
                     max_iter=max_iter, precondition=precondition, boundary_field=boundary_field)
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
        The forces to start with (default :data:`DEFAULT_FORCES`).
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
    nodes = check_nodes([node], fixed)
    e = unit_directions(x, nodes, direction)[0]
    forces = _check_forces(forces)
    k_cover = None if cover is None else np.asarray(cover, dtype=float).ravel()
    if k_cover is not None and not np.any(np.isfinite(k_cover)):
        raise DomainError("cover holds no finite stiffness")
    target = None if k_cover is None else float(np.nanmax(k_cover))
    if not max_force >= forces[-1]:
        raise DomainError(f"max_force {max_force:g} is below the largest force {forces[-1]:g}")
    tracer = CurveTracer(energy, x, fixed, int(node), e, rtol=rtol, retry=True, cross_check=True)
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
