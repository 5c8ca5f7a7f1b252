"""The paper's 3D experiments end to end (SI §3.1 homogeneous prestrain, SI §3.2 pinned sphere,
Fig. 3's rigid ellipsoidal cell with force and torque balance).

Each scene builds its network, applies its boundary, minimises, then measures the linear
stiffness ``k_lin`` (linear response) and the local stress at interior probe nodes, and
returns one frozen :class:`SceneResult`.
"""

from __future__ import annotations

import math
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from nsim_theory.errors import DomainError, NsimError
from nsim_theory.jsonable import jsonable

from .bodies import BodyEnergy, BodyResult, ellipsoid_body, relax_body
from .boundaries import contracted_ball, fixed_shell, prestrain_111, radial_guess
from .energy import SpringEnergy
from .geometry import Network, check_box_fits, check_seed, check_sphere_fits, fcc_sphere
from .nsim3d import log
from .paths import affine_step
from .probes import directions_to_center, linear_stiffness
from .scene_checks import (SceneGeometryError, check_ellipsoid_cell, check_pinned_sphere, check_prestrain,
                           max_bond_strain, physical_flags)
from .solver import ContinuationResult, IterationInfo, MinimizeResult, continuation, minimize
from .stress import local_stress, project

__all__ = ["SceneResult", "BodySceneResult", "SceneGeometryError", "homogeneous_prestrain",
           "homogeneous_prestrain_series",
           "pinned_sphere", "ellipsoid_cell", "SCENES", "PRESETS", "SceneRun", "run_scene", "preset_params"]

AXIS_111 = np.ones(3) / math.sqrt(3.0)


@dataclass(frozen=True, repr=False)
class SceneResult:
    """One scene run: parameters, network, minimisation and probe measurements."""

    scene: str
    params: dict
    network: Network
    solve: MinimizeResult | ContinuationResult
    positions: np.ndarray
    probe_nodes: np.ndarray
    probe_directions: np.ndarray
    k_lin: np.ndarray               # linear stiffness at each probe (NaN if not measured)
    stress: np.ndarray              # local stress projected on the probe direction
    distance: np.ndarray            # distance of each probe node from the centre (reference)
    wall_s: float
    timings: dict = field(default_factory=dict)
    #: why the relaxed network is not physical (:func:`lattice.scene_checks.physical_flags`); empty if it is
    flags: tuple = ()
    #: largest bond strain l/l0 - 1 over bonds with a free end
    max_bond_strain: float = math.nan

    @property
    def success(self) -> bool:
        """The solver converged and the result is physical (no :attr:`flags`)."""
        return bool(self.solve.success) and not self.flags

    @property
    def message(self) -> str:
        """The solver's message, with the flags that refuse success."""
        return "; ".join((self.solve.message, *self.flags))

    def summary(self) -> dict:
        """The JSON object of ``nsim scene run --json``."""
        s = self.solve.summary()
        res = self.solve.result if isinstance(self.solve, ContinuationResult) else self.solve
        out = {"scene": self.scene, "params": self.params, "nodes": self.network.n_nodes,
               "bonds": self.network.n_bonds, "wall_s": round(self.wall_s, 3),
               "success": self.success, "status": s["status"], "message": self.message,
               "solver_success": s["success"], "flags": list(self.flags), "max_bond_strain": self.max_bond_strain,
               "iterations": s["iterations"], "energy": s["energy"], "max_residual": res.max_residual,
               "max_bond_force": res.max_bond_force, "relative_residual": res.relative_residual,
               "max_local_residual": res.max_local_residual,
               "cg_iterations": s.get("cg_iterations"), "network": self.network.summary(),
               "timings": {**self.timings, "peak_memory_mb": res.peak_memory_mb}, "solver_timings": res.timings,
               "probes": int(len(self.probe_nodes))}
        if isinstance(self.solve, ContinuationResult):
            out["load_steps"] = list(self.solve.loads)
            out["failed_loads"] = list(self.solve.failed_loads)
        if len(self.probe_nodes):
            ok = np.isfinite(self.k_lin)
            out["k_lin"] = {"min": float(np.min(self.k_lin[ok])) if ok.any() else None,
                            "median": float(np.median(self.k_lin[ok])) if ok.any() else None,
                            "max": float(np.max(self.k_lin[ok])) if ok.any() else None}
            out["stress"] = {"min": float(self.stress.min()), "median": float(np.median(self.stress)),
                             "max": float(self.stress.max())}
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """Arrays to save (``np.savez``)."""
        return {"positions": np.asarray(self.positions), "reference": self.network.positions,
                "bonds": self.network.bonds, "probe_nodes": self.probe_nodes,
                "probe_directions": self.probe_directions, "k_lin": self.k_lin, "stress": self.stress,
                "distance": self.distance}

    def __repr__(self) -> str:
        return (f"SceneResult(scene={self.scene!r}, success={self.success}, nodes={self.network.n_nodes}, "
                f"probes={len(self.probe_nodes)}, wall_s={self.wall_s:.2f})")


def _pick(rng: np.random.Generator, candidates: np.ndarray, count: int) -> np.ndarray:
    if count <= 0 or len(candidates) == 0:
        return np.zeros(0, dtype=np.int64)
    return np.sort(rng.choice(candidates, size=min(count, len(candidates)), replace=False))


def _pick_log(rng: np.random.Generator, candidates: np.ndarray, r: np.ndarray, count: int) -> np.ndarray:
    """``count`` distinct candidates with distances ``r`` spread uniformly in log r (SI §3.2):
    nodes per unit log r grow as r³, so each is drawn with weight r⁻³ (without replacement)."""
    if count <= 0 or len(candidates) == 0:
        return np.zeros(0, dtype=np.int64)
    if count >= len(candidates):
        return np.sort(candidates)
    w = r[candidates] ** -3.0
    return np.sort(rng.choice(candidates, size=count, replace=False, p=w / w.sum()))


def _stiffness(energy, x, fixed, nodes, directions, timings) -> np.ndarray:
    """k_lin at every probe. Where the batch solve meets negative curvature (AMG-CG sees it
    anywhere in the network), the probes are redone once by the direct factorisation, whose
    inertia decides; if the true Hessian is indefinite there the equilibrium is not a strict
    minimum, k_lin = 1/(e.H^-1.e) has no meaning at any probe, and every probe gets NaN with the
    reason in ``timings["probes_batch_error"]`` (counted in ``timings["probes_failed"]``).
    (Halving the batch cannot help: definiteness is a property of the whole matrix.)"""
    from nsim_theory.errors import ConvergenceError
    try:
        res = linear_stiffness(energy, x, fixed, nodes, directions)
        timings["probes_method"] = getattr(res, "method", "")
        return res.k
    except ConvergenceError as exc:
        timings["probes_batch_error"] = str(exc)
    try:
        res = linear_stiffness(energy, x, fixed, nodes, directions, method="direct")
        timings["probes_method"] = getattr(res, "method", "direct")
        k = np.asarray(res.k, dtype=float)
    except ConvergenceError as exc:
        timings["probes_batch_error"] += f"; direct: {exc}"
        k = np.full(len(nodes), np.nan)
    timings["probes_failed"] = int(np.sum(~np.isfinite(k)))
    return k


def _measure(energy, x, fixed, nodes, directions, timings) -> tuple[np.ndarray, np.ndarray]:
    if len(nodes) == 0:
        return np.zeros(0), np.zeros(0)
    t0 = time.perf_counter()
    k = _stiffness(energy, x, fixed, nodes, directions, timings)
    timings["probes_s"] = round(time.perf_counter() - t0, 3)
    sig = project(local_stress(energy, x)[nodes], directions)
    return k, sig


def _network_and_energy(network, radius, fiber_length, seed, law, mu, timings):
    """The scene's network (built unless given, timed) and its spring energy (law or exp(mu x) - 1)."""
    t0 = time.perf_counter()
    net = network if network is not None else fcc_sphere(radius, fiber_length=fiber_length, seed=seed)
    timings["build_s"] = round(time.perf_counter() - t0, 3)
    energy = SpringEnergy(net, law if law is not None else "exponential",
                          **({} if law is not None else {"mu": mu}))
    return net, energy


def _check_common(radius, mu, fiber_length, probes):
    if not (isinstance(mu, (int, float)) and mu > 0 and math.isfinite(mu)):
        raise DomainError(f"mu must be a positive number, got {mu!r}")
    if probes < 0:
        raise DomainError(f"probes must be >= 0, got {probes!r}")


def homogeneous_prestrain(radius: float = 15.5, strain: float = 0.1, *, mu: float = 100.0,
                          fiber_length: int | None = 12, seed: int = 0, probes: int = 20,
                          margin: float = 5.0, rtol: float = 1e-8, law=None,
                          callback: Callable[[IterationInfo], None] | None = None,
                          network: Network | None = None, x0: np.ndarray | None = None) -> SceneResult:
    """SI §3.1: a sphere whose shell is held at the affine strain diag(γ, -γ/2, -γ/2) along (111).

    The interior starts affine and relaxes; ``probes`` random interior nodes (farther than
    ``margin`` from the shell) get ``k_lin`` along (111) and the local stress projected on
    (111). Defaults are the paper's (μ = 100, L_f = 12, R = 15.5); ``law`` overrides
    ``exp(mu x) - 1``.
    """
    _check_common(radius, mu, fiber_length, probes)
    check_prestrain(_sphere_radius(network, radius), strain, margin=margin,
                    probes=probes)
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    net, energy = _network_and_energy(network, radius, fiber_length, seed, law, mu, timings)
    bnd = fixed_shell(net, prestrain_111(strain))
    start = bnd.positions if x0 is None else np.where(bnd.fixed[:, None], bnd.positions, x0)
    t1 = time.perf_counter()
    res = minimize(energy, start, bnd.fixed, rtol=rtol, callback=callback)
    timings["minimize_s"] = round(time.perf_counter() - t1, 3)
    r = np.linalg.norm(net.positions, axis=1)
    rng = np.random.default_rng(seed + 1)
    nodes = _pick(rng, np.nonzero(~bnd.fixed & (r < net.radius - margin))[0], probes)
    dirs = np.broadcast_to(AXIS_111, (len(nodes), 3)).copy()
    k, sig = _measure(energy, res.positions, bnd.fixed, nodes, dirs, timings) if res.success else \
        (np.full(len(nodes), np.nan), np.full(len(nodes), np.nan))
    params = {"radius": float(net.radius), "strain": strain, "mu": mu, "fiber_length": net.fiber_length,
              "seed": seed, "law": str(energy.law.f), "rtol": rtol}
    return SceneResult("homogeneous-prestrain", params, net, res, res.positions, nodes, dirs, k, sig,
                       r[nodes], time.perf_counter() - t0, timings,
                       physical_flags(net, res.positions, bnd.fixed, res, energy.law),
                       max_bond_strain(net, res.positions, bnd.fixed))


def homogeneous_prestrain_series(strains, radius: float = 15.5, **kwargs) -> list[SceneResult]:
    """The prestrain series of SI Fig. 6: one network, increasing strains, each solve
    starting from the previous equilibrium mapped affinely to the new boundary.

    A strain whose solve fails is retried (:func:`lattice.paths.affine_step`: halved strain
    increments from the last equilibrium, then from rest); its ``params`` then say ``path``
    (``"substeps"``, ``"rest"`` or ``"failed"``) and ``path_attempts``. A strain that still
    fails is returned unconverged and the next one starts from the last equilibrium."""
    strains = [float(s) for s in strains]
    if not strains:
        raise DomainError("give at least one strain")
    seed = kwargs.get("seed", 0)
    net = kwargs.pop("network", None) or fcc_sphere(radius, fiber_length=kwargs.get("fiber_length", 12), seed=seed)
    out: list[SceneResult] = []
    prev_x, prev_f, prev_s = None, None, 0.0
    for s in strains:
        f = prestrain_111(s)
        x0 = None if prev_x is None else (prev_x @ np.linalg.inv(prev_f).T) @ f.T
        res = homogeneous_prestrain(radius, s, network=net, x0=x0, **kwargs)
        if not res.solve.success:     # retry: halved strain increments from the last equilibrium, then from rest
            step = affine_step(_scene_energy(net, kwargs), net.shell, prestrain_111, s, start=prev_x,
                               load_from=0.0 if prev_x is None else prev_s, rtol=kwargs.get("rtol", 1e-8),
                               paths=("substeps", "rest"))
            if step.success:
                res = homogeneous_prestrain(radius, s, network=net, x0=step.positions, **kwargs)
            res = replace(res, params={**res.params, "path": step.path, "path_attempts": list(step.attempts)})
        out.append(res)
        if res.success:
            prev_x, prev_f, prev_s = np.asarray(res.positions), f, s
    return out


def _scene_energy(net: Network, kwargs: dict) -> SpringEnergy:
    """The spring energy a scene builds from its ``law``/``mu`` keywords (for a retry outside it)."""
    law = kwargs.get("law")
    return SpringEnergy(net, law if law is not None else "exponential",
                        **({} if law is not None else {"mu": kwargs.get("mu", 100.0)}))


def pinned_sphere(radius: float = 25.5, contraction: float = 0.55, *, cell_radius: float = 5.1,
                  mu: float = 50.0, fiber_length: int | None = 22, seed: int = 0, steps: int | None = None,
                  probes: int = 20, margin: float = 5.0, rtol: float = 1e-8, law=None,
                  callback: Callable[[float, MinimizeResult], None] | None = None,
                  network: Network | None = None, probe_spacing: str = "uniform") -> SceneResult:
    """SI §3.2 as a pinned sphere: nodes within ``cell_radius`` held at positions shrunk by
    ``contraction`` (0.55 = 55 %), the shell fixed, the rest relaxed by load continuation
    (``steps`` initial load steps, default one per 15 % of contraction; the first guess is
    the linear-elastic radial field). Probes: ``k_lin`` towards the centre and the local
    radial stress at random nodes between the cell and ``margin`` from the shell, drawn
    uniformly among nodes (``probe_spacing="uniform"``) or with distances uniform in log r
    (``"log"``, SI §3.2).
    """
    if probe_spacing not in ("uniform", "log"):
        raise DomainError(f"probe_spacing must be 'uniform' or 'log', got {probe_spacing!r}")
    _check_common(radius, mu, fiber_length, probes)
    check_pinned_sphere(_sphere_radius(network, radius), contraction,
                        cell_radius, margin=margin, probes=probes)
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    net, energy = _network_and_energy(network, radius, fiber_length, seed, law, mu, timings)
    bnd = contracted_ball(net, cell_radius, contraction)
    steps = max(1, math.ceil(contraction / 0.15)) if steps is None else int(steps)
    t1 = time.perf_counter()
    res = continuation(energy, lambda s: radial_guess(net, cell_radius, contraction * s), bnd.fixed,
                       steps=steps, rtol=rtol, callback=callback)
    timings["minimize_s"] = round(time.perf_counter() - t1, 3)
    r = np.linalg.norm(net.positions, axis=1)
    rng = np.random.default_rng(seed + 1)
    cand = np.nonzero(~bnd.fixed & (r > cell_radius + 1) & (r < net.radius - margin))[0]
    nodes = _pick(rng, cand, probes) if probe_spacing == "uniform" else _pick_log(rng, cand, r, probes)
    dirs = directions_to_center(res.positions, nodes)
    k, sig = _measure(energy, res.positions, bnd.fixed, nodes, dirs, timings) if res.success else \
        (np.full(len(nodes), np.nan), np.full(len(nodes), np.nan))
    params = {"radius": float(net.radius), "contraction": contraction, "cell_radius": cell_radius, "mu": mu,
              "fiber_length": net.fiber_length, "seed": seed, "law": str(energy.law.f), "rtol": rtol,
              "initial_steps": steps, "probe_spacing": probe_spacing}
    return SceneResult("pinned-sphere", params, net, res, res.positions, nodes, dirs, k, sig, r[nodes],
                       time.perf_counter() - t0, timings,
                       physical_flags(net, res.positions, bnd.fixed, res, energy.law),
                       max_bond_strain(net, res.positions, bnd.fixed))


@dataclass(frozen=True, repr=False)
class BodySceneResult(SceneResult):
    """A scene with a rigid body: adds the body's balance and the probes' classes."""

    body: BodyResult | None = None
    probe_class: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U13"))
    k_lin_baseline: np.ndarray | None = None   # k_lin at the same probes with no contraction
    body_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def summary(self) -> dict:
        out = super().summary()
        b = self.body
        out.update({"net_force": [float(v) for v in b.net_force], "net_torque": [float(v) for v in b.net_torque],
                    "body_nodes": b.body_nodes, "total_force": b.total_force, "total_torque": b.total_torque,
                    "relative_force": b.relative_force, "relative_torque": b.relative_torque,
                    "body_translation": [float(v) for v in b.translation],
                    "body_rotation_rad": float(np.linalg.norm(b.rotation))})
        groups = {}
        for name in ("along", "perpendicular"):
            sel = (self.probe_class == name) & np.isfinite(self.k_lin)
            if sel.any():
                groups[name] = {"n": int(sel.sum()), "median": float(np.median(self.k_lin[sel])),
                                "min": float(self.k_lin[sel].min()), "max": float(self.k_lin[sel].max())}
                if self.k_lin_baseline is not None:
                    groups[name]["baseline_median"] = float(np.median(self.k_lin_baseline[sel]))
        if groups:
            out["k_lin_by_direction"] = groups
            out["probe_table"] = [
                {"node": int(n), "class": str(c), "distance": round(float(d), 4), "k_lin": float(k),
                 **({"k_lin_baseline": float(kb)} if self.k_lin_baseline is not None else {})}
                for n, c, d, k, kb in zip(self.probe_nodes, self.probe_class, self.distance, self.k_lin,
                                          self.k_lin_baseline if self.k_lin_baseline is not None
                                          else np.full(len(self.k_lin), np.nan))]
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        out = super().arrays()
        out["body_nodes"] = np.asarray(self.body_index)
        out["probe_class"] = np.asarray(self.probe_class)
        if self.k_lin_baseline is not None:
            out["k_lin_baseline"] = self.k_lin_baseline
        return out


def _plane_probes(net: Network, body, free: np.ndarray, count: int, margin: float,
                  normal: np.ndarray, cone_deg: float = 30.0, whole_plane: bool = False
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Free nodes in the plane through the body centre with ``normal`` (it contains the long
    axis), outside the body and farther than ``margin`` from the shell: "along" the axis beyond
    a tip (axial coordinate past the long semi-axis, within ``cone_deg`` of the axis as seen
    from the tip, widened by the body's half-width), or "perpendicular" (within ``cone_deg`` of
    the mid-plane as seen from the centre); ``count`` per class spread evenly in distance (all of
    them for ``count < 0``). A cone from the *centre* would count the body's flanks as "along"
    (at R = 15.5 its three nearest such probes read k_lin/k0 = 0.94, the probes past the tips
    1e4-5e4)."""
    rel = net.positions - body.center
    dist = np.linalg.norm(rel, axis=1)
    loc = rel @ body.frame / body.semi_axes
    rho = np.sqrt(np.einsum("ij,ij->i", loc, loc))
    ok = free & (np.abs(rel @ normal) < 0.3) & (rho > 1.0) & (np.linalg.norm(net.positions, axis=1)
                                                               < net.radius - margin)
    z = np.abs(rel @ body.axis)
    lateral = np.sqrt(np.maximum(dist ** 2 - z ** 2, 0.0))
    tan = math.tan(math.radians(cone_deg))
    along = (z > body.semi_axes[0]) & (lateral <= float(np.max(body.semi_axes[1:])) + tan * (z - body.semi_axes[0]))
    across = z <= math.sin(math.radians(cone_deg)) * dist
    nodes, classes = [], []
    for name, sel in (("along", along), ("perpendicular", across)):
        cand = np.nonzero(ok & sel)[0]
        cand = cand[np.argsort(dist[cand], kind="stable")]
        if count >= 0 and len(cand) > count:
            cand = cand[np.unique(np.round(np.linspace(0, len(cand) - 1, count)).astype(int))] if count else cand[:0]
        nodes.append(cand)
        classes.append(np.full(len(cand), name))
    if whole_plane:     # every other plane node too (Fig. 3a's 352 points), class "oblique"
        rest = np.setdiff1d(np.nonzero(ok)[0], np.concatenate(nodes))
        nodes.append(rest)
        classes.append(np.full(len(rest), "oblique"))
    return np.concatenate(nodes).astype(np.int64), np.concatenate(classes).astype("<U13")


def ellipsoid_cell(radius: float = 15.5, contraction: float = 0.5, *, semi_axes=(7.1, 1.4, 1.4),
                   axis=(1.0, 1.0, 1.0), mu: float = 50.0, fiber_length: int | None = 10, seed: int = 0,
                   steps: int | None = None, probes: int = 4, margin: float = 5.0, rtol: float = 1e-8,
                   baseline: bool = False, law=None,
                   callback: Callable[[float, MinimizeResult], None] | None = None,
                   network: Network | None = None, whole_plane: bool = False) -> BodySceneResult:
    """Fig. 3: a rigid ellipsoidal cell contracted along its long axis, force and torque balanced.

    The nodes inside the ellipsoid (``semi_axes``, long axis along ``axis``; the paper's cell
    is 14.2 x 2.8 x 2.8 along (111)) move as one rigid body contracted by ``contraction``
    along its long axis; the shell is fixed; the free nodes and the body's six rigid degrees
    of freedom are relaxed together (:func:`lattice.bodies.relax_body`). Probes: ``probes``
    free nodes per class in the plane that contains the long axis (normal ``axis x (1,-1,0)``
    rotated into that plane; (1,-1,0)/sqrt 2 for the (111) axis), along the axis and
    perpendicular to it, ``k_lin`` towards the cell centre; ``baseline`` also measures them
    with no contraction (Fig. 3c's non-contracting cell). The paper's system is
    ``radius=25.5``; the default 15.5 runs in well under a minute. ``whole_plane`` also probes
    every other node of that plane (class ``"oblique"``): Fig. 3a's full set.
    """
    _check_common(radius, mu, fiber_length, probes if probes >= 0 else 0)
    check_ellipsoid_cell(_sphere_radius(network, radius), contraction,
                         semi_axes, margin=margin, probes=probes)
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    net, energy = _network_and_energy(network, radius, fiber_length, seed, law, mu, timings)
    body = ellipsoid_body(net, semi_axes, axis=axis, contraction=contraction)
    t1 = time.perf_counter()
    res = relax_body(energy, body, net.shell, steps=steps, rtol=rtol, callback=callback)
    timings["minimize_s"] = round(time.perf_counter() - t1, 3)
    be = BodyEnergy(energy, body)
    rfixed = be.fixed(net.shell)
    helper = np.array([1.0, -1.0, 0.0])
    normal = helper - (helper @ body.axis) * body.axis
    if np.linalg.norm(normal) < 1e-6:
        normal = body.frame[:, 2]
    normal = normal / np.linalg.norm(normal)
    free_nodes = ~rfixed[:net.n_nodes]
    nodes, classes = _plane_probes(net, body, free_nodes, probes, margin, normal, whole_plane=whole_plane)
    center = body.center + res.translation
    dirs = directions_to_center(res.positions, nodes, center)
    k = np.full(len(nodes), np.nan)
    sig = np.full(len(nodes), np.nan)
    k_base = None
    if res.success and len(nodes):
        t2 = time.perf_counter()
        k = _stiffness(be, res.state, rfixed, nodes, dirs, timings)
        timings["probes_s"] = round(time.perf_counter() - t2, 3)
        sig = project(local_stress(be.inner, res.positions)[nodes], dirs)
    if baseline and len(nodes):
        t2 = time.perf_counter()
        be0 = BodyEnergy(energy, body.with_deformation(np.eye(3)))
        ref_dirs = directions_to_center(net.positions, nodes, body.center)
        k_base = linear_stiffness(be0, be0.state(), rfixed, nodes, ref_dirs).k
        timings["baseline_probes_s"] = round(time.perf_counter() - t2, 3)
    params = {"radius": float(net.radius), "contraction": contraction, "semi_axes": [float(a) for a in semi_axes],
              "axis": [float(a) for a in body.axis], "mu": mu, "fiber_length": net.fiber_length, "seed": seed,
              "law": str(energy.law.f), "rtol": rtol, "probe_plane_normal": [float(v) for v in normal]}
    dist = np.linalg.norm(net.positions[nodes] - body.center, axis=1)
    held = net.shell.copy()
    held[np.asarray(body.nodes)] = True
    return BodySceneResult("ellipsoid-cell", params, net, res.solve, res.positions, nodes, dirs, k, sig, dist,
                           time.perf_counter() - t0, timings,
                           physical_flags(net, res.positions, held, res.solve, energy.law),
                           max_bond_strain(net, res.positions, held), body=res, probe_class=classes,
                           k_lin_baseline=k_base, body_index=np.array(body.nodes))


#: scene name -> function
SCENES = {"homogeneous-prestrain": homogeneous_prestrain, "pinned-sphere": pinned_sphere,
          "ellipsoid-cell": ellipsoid_cell}


# ============================================================================ NSIM scenes with presets
#: scene -> preset -> parameters. ``paper`` = the SI's; ``default`` = the smallest setting the
#: convergence study (docs/nsim3d.md) shows still resolves the paper's claims; ``quick`` = tests.
#: Shared keys: ``mu`` and ``fiber_length`` (the spring law exp(mu x) - 1 and the network),
#: ``realisations``, ``reference_target`` and ``reference_radius`` (the reference curve: at most
#: ``realisations`` per force, fewer where the standard error of ln k_nl reaches
#: ``reference_target`` -- 0 runs all of them at every force, the paper's fixed count), ``box`` and ``strains``
#: (the isotropic macro calibration box and its number of strain steps).
PRESETS: dict[str, dict[str, dict]] = {
    "reference-curve": {
        "paper": dict(radius=25.5, mu=50.0, fiber_length=10, realisations=20, reference_target=0.0),
        "default": dict(radius=12.0, mu=50.0, fiber_length=10, realisations=4, reference_target=0.0),
        "quick": dict(radius=6.0, mu=50.0, fiber_length=5, realisations=2, reference_target=0.0),
    },
    "macro-calibration": {
        "paper": dict(box=40, mu=50.0, fiber_length=10, strains=30, realisations=20, reference_target=0.0,
                      reference_radius=25.5),
        "default": dict(box=8, mu=50.0, fiber_length=10, strains=30, realisations=4, reference_target=0.0,
                        reference_radius=12.0),
        "quick": dict(box=3, mu=50.0, fiber_length=5, strains=16, realisations=2, reference_target=0.0,
                      reference_radius=6.0),
    },
    "homogeneous-prestrain": {
        "paper": dict(radius=15.5, mu=100.0, fiber_length=12, prestrains=(0.003, 0.01, 0.02, 0.04, 0.07, 0.1),
                      probes=40, margin=5.0, realisations=20, reference_target=0.0, reference_radius=15.5, box=40,
                      strains=30),
        "default": dict(radius=12.0, mu=100.0, fiber_length=12, prestrains=(0.003, 0.01, 0.02, 0.04, 0.07, 0.1),
                        probes=30, margin=4.0, realisations=4, reference_target=0.0, reference_radius=12.0, box=8,
                        strains=30),
        "quick": dict(radius=6.0, mu=100.0, fiber_length=5, prestrains=(0.01, 0.03, 0.06), probes=10,
                      margin=2.0, realisations=2, reference_target=0.0, reference_radius=6.0, box=3, strains=16),
    },
    "pinned-sphere": {
        "paper": dict(radius=25.5, contraction=0.55, cell_radius=5.1, mu=50.0, fiber_length=22, probes=1000,
                      margin=5.0, realisations=20, reference_target=0.0, reference_radius=25.5, box=40, strains=30,
                      linear_control=True),
        # the paper's geometry scaled by R/25.5 (cell 5.1 -> 2.4, margin 5 -> 2.4): with the paper's
        # 5.1 cell at R = 12 bonds reach 1e10 and 397 of 400 probes leave the reference curve.
        # Convergence study (docs/nsim3d.md, 3 seeds per row): with 400 probes the decay exponent's
        # interval separates from the linear control's in 3 of 3 seeds at R = 10, 12 and 16 (150
        # probes: 2 of 3 at every R up to 20.5); at R = 10 the exponent is still flattened (1.16
        # against 1.71-1.73 at R = 12-16), so R = 12 with 400 probes
        "default": dict(radius=12.0, contraction=0.55, cell_radius=2.4, mu=50.0, fiber_length=10, probes=400,
                        margin=2.4, realisations=4, reference_target=0.0, reference_radius=12.0, box=8, strains=30,
                        linear_control=True),
        "quick": dict(radius=8.0, contraction=0.3, cell_radius=2.6, mu=50.0, fiber_length=6, probes=40,
                      margin=1.5, realisations=2, reference_target=0.0, reference_radius=6.0, box=3, strains=16,
                      linear_control=True),
    },
    "ellipsoid-cell": {
        "paper": dict(radius=25.5, contraction=0.5, semi_axes=(7.1, 1.4, 1.4), mu=50.0, fiber_length=10,
                      probes=-1, margin=5.0, realisations=20, reference_target=0.0, reference_radius=25.5, box=40,
                      strains=30,
                      baseline=True, linear_control=True),
        # measured (docs/nsim3d.md, "Ellipsoid default"): at R = 15.5 the probes nearest the tips
        # leave the reference (bonds at 3e5) and NSIM's decay along the axis is -2.4 against the
        # true 4.3; at R = 20.5 NSIM follows it (3.26 vs 3.15) and Fig. 3c holds (398 k0 vs 1.05)
        "default": dict(radius=20.5, contraction=0.5, semi_axes=(7.1, 1.4, 1.4), mu=50.0, fiber_length=10,
                        probes=-1, margin=4.0, realisations=4, reference_target=0.0, reference_radius=12.0, box=8,
                        strains=30,
                        baseline=True, linear_control=True),
        "quick": dict(radius=8.0, contraction=0.3, semi_axes=(3.6, 1.2, 1.2), mu=50.0, fiber_length=6,
                      probes=-1, margin=1.5, realisations=2, reference_target=0.0, reference_radius=6.0, box=3,
                      strains=16,
                      baseline=True, linear_control=True),
    },
}


@dataclass(frozen=True, repr=False)
class SceneRun:
    """One ``nsim scene run``: the scene's parameters, every number it measured (with its
    uncertainty, nested in ``results``), the arrays behind the figures, and timings.
    :meth:`to_dict` is the JSON-able summary; :meth:`scalars` its flat scalar part (for sweeps)."""

    scene: str
    preset: str
    params: dict
    seed: int
    success: bool
    message: str
    results: dict
    arrays: dict = field(default_factory=dict)
    wall_s: float = 0.0
    timings: dict = field(default_factory=dict)
    #: the relaxed scene (a SceneResult; the last prestrain of a series) for VTK export, or None
    scene_result: object = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        import nsim_theory
        return {"scene": self.scene, "preset": self.preset, "seed": self.seed, "params": jsonable(self.params),
                "library_version": nsim_theory.__version__, "success": self.success, "message": self.message,
                **jsonable(self.results), "wall_s": round(self.wall_s, 3), "timings": dict(self.timings)}

    def scalars(self) -> dict:
        """The top-level numbers and flags of :meth:`to_dict` (no lists or nested objects)."""
        return {k: v for k, v in self.to_dict().items() if isinstance(v, (int, float, str, bool)) or v is None}

    def __repr__(self) -> str:
        return f"SceneRun(scene={self.scene!r}, preset={self.preset!r}, success={self.success}, wall_s={self.wall_s:.1f})"


def preset_params(scene: str, preset: str = "default", overrides: dict | None = None) -> tuple[dict, dict]:
    """(scene parameters, law parameters): the preset with ``overrides`` applied; override keys
    the preset does not know are the spring law's parameters (e.g. ``a`` of ``exp(a*x) - 1``)."""
    if scene not in PRESETS:
        raise DomainError(f"unknown scene {scene!r}; scenes: {', '.join(PRESETS)}")
    if preset not in PRESETS[scene]:
        raise DomainError(f"unknown preset {preset!r}; presets: {', '.join(PRESETS[scene])}")
    p = dict(PRESETS[scene][preset])
    law_params = {}
    for k, v in (overrides or {}).items():
        if k in p:
            old = p[k]
            if isinstance(old, bool):
                p[k] = bool(v)
            elif isinstance(old, int) and math.isfinite(float(v)) and float(v) == int(float(v)):
                p[k] = int(v)
            elif isinstance(old, (tuple, list)):
                vals = tuple(float(x) for x in (v if isinstance(v, (tuple, list)) else (v,)))
                if k == "semi_axes" and len(vals) != 3:
                    raise DomainError(f"semi_axes needs three numbers (a,b,c), got {len(vals)}")
                p[k] = vals
            elif isinstance(v, (tuple, list)):
                raise DomainError(f"parameter {k} takes one number, got {len(v)}")
            else:
                p[k] = float(v)
        else:
            law_params[k] = v
    return p, law_params


def _scene_law(law, mu: float, law_params: dict, domain: tuple[float, float] | None = None):
    from nsim_theory import Law, as_law
    if law is None:
        if law_params:
            raise DomainError(f"unknown parameter(s) {', '.join(law_params)} for the default law exp(mu x) - 1 "
                              "(its parameter is mu)")
        law, law_params = "exponential", {"mu": mu}
    if domain is None:
        return as_law(law, **law_params)
    if isinstance(law, Law):
        raise DomainError("domain= applies to a law given by name or expression; a Law carries its own")
    return Law(law, domain=domain, **law_params)


def _sphere_radius(network, radius: float) -> float:
    """The radius a scene's geometry is checked at: a given network's own, else the one asked for."""
    return network.radius if network is not None and network.radius else radius


# ---------------------------------------------------------------------------- cache
# Bump when a change alters what the minimiser, probes or macro box return for the same inputs: a
# cached result from older code is then recomputed, not reused (epoch 2: issue 13's probe minimiser
# reaches every force, and a macro step counts as relaxed only at the 1e-6 local residual;
# epoch 3: a stalled minimisation moves its unbalanced nodes one at a time, so steps that failed relax;
# epoch 4: a curve's direct step may take 400 Newton iterations, not 100, so strong-regime steps that
# went to the retries -- or failed on every path -- converge directly, to a neighbouring minimum;
# epoch 5: a curve and the macro box hand one AMG hierarchy from force to force, so a snap-through
# force may land in a neighbouring minimum, 1.6e-5 apart in displacement at R = 25.5).
CACHE_EPOCH = 5


def _cache_key(kind: str, payload: dict) -> str:
    import hashlib
    import json

    import nsim_theory
    text = json.dumps(jsonable({**payload, "cache_epoch": CACHE_EPOCH,
                                "library_version": nsim_theory.__version__}), sort_keys=True)
    return f"{kind}-{hashlib.sha1(text.encode()).hexdigest()[:16]}"


def _reference_rule(p: dict):
    """The preset's realisation rule: ``reference_target`` > 0 stops adding realisations at a
    force once the standard error of ln k_nl is below it (``realisations`` the maximum);
    0 or absent: every realisation runs every force (the paper's fixed count)."""
    from .nsim3d import RealisationRule
    target = float(p.get("reference_target", 0.0) or 0.0)
    return RealisationRule(target) if target > 0 else None


def _reference_cache(law, radius, fiber_length, seeds, cache_dir, rule) -> tuple[dict, Path | None]:
    """The reference's cache payload and file (None without a cache)."""
    payload = {"law": str(law.f), "radius": float(radius), "fiber_length": fiber_length, "seeds": list(seeds)}
    if rule is not None:        # fixed-count and adaptive references are cached apart
        payload["rule"] = rule.to_dict(len(seeds))
    return payload, None if cache_dir is None else Path(cache_dir) / (_cache_key("reference", payload) + ".npz")


def _cached_reference(law, radius, fiber_length, seeds, cache_dir, timings, workers=1, rule=None, pool=None):
    """The reference curve from the cache, else computed (its realisations on ``pool``, or on a
    spawn pool of ``workers`` processes when > 1) and cached."""
    from .nsim3d import Reference3D, reference_curve
    payload, path = _reference_cache(law, radius, fiber_length, seeds, cache_dir, rule)
    t0 = time.perf_counter()
    log.info("reference curve R = %g, L_f = %s, %d seeds: %s", radius, fiber_length, len(seeds),
             f"read from {path}" if path is not None and path.exists() else
             f"computing on {workers} process{'es' if workers > 1 else ''}")
    if path is not None and path.exists():
        with np.load(path) as z:
            ref = Reference3D.from_arrays(dict(z), payload)
        timings["reference_s"] = round(time.perf_counter() - t0, 3)
        timings["reference_cached"] = True
        return ref
    if pool is not None:
        ref = reference_curve(law, radius, fiber_length, seeds, executor=pool, rule=rule, batch=workers)
    elif workers > 1:
        with _reference_pool(workers) as own:
            ref = reference_curve(law, radius, fiber_length, seeds, executor=own, rule=rule, batch=workers)
    else:
        ref = reference_curve(law, radius, fiber_length, seeds, rule=rule)
    timings["reference_workers"] = int(workers)
    if path is not None:
        _save_npz(path, ref.arrays())
    timings["reference_s"] = round(time.perf_counter() - t0, 3)
    timings["reference_cached"] = False
    return ref


def _reference_pool(workers: int):
    from .linalg import freed_memory_kept
    from .sweep import _process_pool
    return _process_pool(workers, 1, keep_freed=freed_memory_kept())


class ReferenceBeside:
    """A scene's remote reference curve, read from the cache or computed, as a context manager.

    With ``workers`` > 1 and no cached curve, its realisations run on a process pool of
    ``workers`` driven from a background thread, while the caller goes on in the main process
    with what does not need the curve (the macro box, relaxing and probing the scene): run after
    the reference, those left a core idle for 13.8 of Fig. 3's 49.6 min (docs/nsim3d.md).
    :meth:`result` waits for the curve (``timings["reference_wait_s"]``). Otherwise the curve
    is read or computed at once, as before. Leaving the block on an error waits for the running
    reference so that it is cached (a rerun then starts from it; Ctrl-C stops it); on Ctrl-C, or
    when that wait is interrupted, the pool's workers are terminated. While the workers run, this
    process's BLAS/OpenMP/MKL pools (PARDISO's probes) are limited to the cores the workers leave,
    at least one: MKL's default of every core would put 4 threads on 2 cores beside 2 workers.
    """

    def __init__(self, law, radius, fiber_length, seeds, cache_dir, timings: dict, workers: int = 1, rule=None):
        self._args = (law, radius, fiber_length, tuple(seeds), cache_dir, timings, int(workers), rule)
        self._timings = timings
        self._value = None
        self._future = None
        self._limits = None

    def __enter__(self) -> "ReferenceBeside":
        import concurrent.futures as cf
        law, radius, fiber_length, seeds, cache_dir, timings, workers, rule = self._args
        _, path = _reference_cache(law, radius, fiber_length, seeds, cache_dir, rule)
        if workers > 1 and not (path is not None and path.exists()):
            self._pool = _reference_pool(workers)
            from threadpoolctl import threadpool_limits
            from .direct import backends
            backends()          # loads MKL (PARDISO) now: threadpoolctl limits only what is loaded
            self._limits = threadpool_limits(limits=max(1, (os.cpu_count() or 1) - workers))
            self._thread = cf.ThreadPoolExecutor(1, thread_name_prefix="nsim-reference")
            self._future = self._thread.submit(_cached_reference, *self._args, pool=self._pool)
            timings["reference_beside"] = True
            log.info("reference curve: the macro box and the scene go on beside it in this process")
        else:
            self._value = _cached_reference(*self._args)
        return self

    def result(self):
        """The reference curve (:class:`lattice.nsim3d.Reference3D`), waiting for it if need be."""
        if self._future is None:
            return self._value
        t0 = time.perf_counter()
        if not self._future.done():
            log.info("waiting for the reference curve")
        ref = self._future.result()
        self._timings["reference_wait_s"] = round(time.perf_counter() - t0, 3)
        self._unlimit()
        return ref

    def _unlimit(self) -> None:
        if self._limits is not None:
            self._limits.restore_original_limits()
            self._limits = None

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._future is None:
            return False
        try:
            if exc_type is not None and not issubclass(exc_type, KeyboardInterrupt) and not self._future.done():
                log.warning("%s: %s -- finishing the reference curve so that it is cached (Ctrl-C stops it)",
                            exc_type.__name__, exc)
                try:
                    self._future.result()
                except Exception as ref_exc:       # noqa: BLE001 -- the scene's error is the one raised
                    log.warning("the reference curve failed too: %s: %s", type(ref_exc).__name__, ref_exc)
        finally:
            if not self._future.done():            # Ctrl-C, here or in the scene
                self._terminate()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._thread.shutdown(wait=True)
            self._unlimit()
        return False

    def _terminate(self) -> None:
        stop = getattr(self._pool, "terminate_workers", None)     # Python >= 3.14
        if stop is not None:
            stop()
            return
        for proc in list((getattr(self._pool, "_processes", None) or {}).values()):
            proc.terminate()


def _cached_macro(law, n, fiber_length, strains, geometry, seed, cache_dir, timings, key="macro"):
    import json
    from .nsim3d import MacroRheology, macro_rheology
    g = np.geomspace(1e-5, 0.46, int(strains))
    payload = {"law": str(law.f), "n": int(n), "fiber_length": fiber_length, "strains": int(strains),
               "geometry": geometry, "seed": int(seed)}
    t0 = time.perf_counter()
    base = None if cache_dir is None else Path(cache_dir) / _cache_key(f"macro-{geometry}", payload)
    if base is not None and base.with_suffix(".npz").exists() and base.with_suffix(".json").exists():
        with np.load(base.with_suffix(".npz")) as z:
            mac = MacroRheology.from_arrays(dict(z), json.loads(base.with_suffix(".json").read_text()))
        timings[f"{key}_s"] = round(time.perf_counter() - t0, 3)
        timings[f"{key}_cached"] = True
        return mac
    log.info("macro box %d^3 %s, L_f = %s, %d strains: computing", n, geometry, fiber_length, int(strains))
    mac = macro_rheology(law, n, geometry, strains=g, fiber_length=fiber_length, seed=seed)
    if base is not None:
        _save_npz(base.with_suffix(".npz"), mac.arrays())
        from nsim_theory.atomic import write_atomic
        write_atomic(base.with_suffix(".json"), json.dumps(jsonable(mac.to_dict())))
    timings[f"{key}_s"] = round(time.perf_counter() - t0, 3)
    timings[f"{key}_cached"] = False
    return mac


def _save_npz(path: Path, arrays: dict) -> None:
    import io
    from nsim_theory.atomic import write_atomic
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_atomic(path, buf.getvalue())


# ---------------------------------------------------------------------------- runners
class Calibrations:
    """What NSIM calibrates a scene on: the remote reference (possibly still computing beside
    the caller, :class:`ReferenceBeside`) and the isotropic macro box. :meth:`result` gives
    ``(reference, macro box, calibration, the theory route's calibration)``."""

    def __init__(self, law, reference: ReferenceBeside, macro):
        self.law, self.reference, self.macro = law, reference, macro

    def result(self) -> tuple:
        from .nsim3d import calibrate_3d, theory_reference
        ref = self.reference.result()
        return (ref, self.macro, calibrate_3d(ref, self.macro),
                calibrate_3d(theory_reference(self.law, ref.k0), self.macro))


@contextmanager
def _calibrations(law, p, seed, cache_dir, timings, workers=1):
    """The scene's :class:`Calibrations`: the reference starts (beside the caller with
    ``workers`` > 1), the macro box is computed, then the block runs the scene and asks for
    :meth:`Calibrations.result` when it needs NSIM."""
    seeds = tuple(range(1000, 1000 + int(p["realisations"])))
    with ReferenceBeside(law, p.get("reference_radius", p.get("radius")), p["fiber_length"], seeds, cache_dir,
                         timings, workers, _reference_rule(p)) as ref:
        mac = _cached_macro(law, p["box"], p["fiber_length"], p["strains"], "isotropic", 0, cache_dir, timings)
        yield Calibrations(law, ref, mac)


def _calibration_dict(c) -> dict:
    return {"success": c.success, "message": c.message, "a": c.a_Pa_per_pN, "a_err": c.a_err_Pa_per_pN,
            "ln_a_err": c.ln_a_err, "stiffening_range": list(c.stiffening_range),
            "exponent_macro": c.exponent_macro, "exponent_micro": c.exponent_micro}


def _solver_dict(solve) -> dict:
    res = solve.result if isinstance(solve, ContinuationResult) else solve
    out = solve.summary()
    out.pop("timings", None)
    out.update({"max_residual": res.max_residual, "max_bond_force": res.max_bond_force,
                "relative_residual": res.relative_residual})
    return jsonable(out)


def _scene_timings(sc: SceneResult) -> dict:
    """The scene's own phases (build, minimisation, probes) lifted into the run's timings, so
    ``--json`` shows ``timings.minimize_s`` beside ``timings.probes_s``."""
    keep = ("build_s", "minimize_s", "probes_s", "baseline_probes_s", "probes_failed", "probes_method")
    return {k: v for k, v in sc.timings.items() if k in keep}


def _common_results(scene_res: SceneResult, probes, metrics, ref, mac, cal, cal_t, local_residual) -> dict:
    res = scene_res.solve.result if isinstance(scene_res.solve, ContinuationResult) else scene_res.solve
    reg = metrics["regression"]
    s = scene_res.summary()
    return {
        "nodes": s["nodes"], "bonds": s["bonds"], "iterations": s["iterations"], "energy": s["energy"],
        "max_residual": s["max_residual"], "status": s["status"],
        "success_solver": bool(scene_res.solve.success), "flags": list(scene_res.flags),
        "max_bond_strain": scene_res.max_bond_strain, "max_local_residual": local_residual,
        "max_bond_force": res.max_bond_force, "relative_residual": res.relative_residual,
        "regression_exponent": reg["exponent"], "regression_exponent_err": reg["exponent_err"],
        "regression_prefactor": reg["prefactor"], "regression_prefactor_log_err": reg["prefactor_log_err"],
        "regression_true_on_nsim_exponent": metrics["regression_true_on_nsim"]["exponent"],
        "regression_true_on_nsim_prefactor": metrics["regression_true_on_nsim"]["prefactor"],
        "rho_klin_r": metrics["rho_klin_r"]["rho"], "rho_sigma_r": metrics["rho_sigma_r"]["rho"],
        "rho_klin_sigma": metrics["rho_klin_sigma"]["rho"],
        "within_factor_2": metrics["within_factor_2"]["value"],
        "calibration_a": cal.a_Pa_per_pN, "calibration_a_err": cal.a_err_Pa_per_pN,
        "calibration_a_theory": cal_t.a_Pa_per_pN, "outside_nsim": metrics["outside_nsim"],
        "probes": metrics["probes"], "k0": ref.k0, "k0_err": ref.k0_err,
        "metrics": metrics, "calibration": _calibration_dict(cal), "calibration_theory": _calibration_dict(cal_t),
        "reference": ref.to_dict(), "macro": mac.to_dict(), "solver": _solver_dict(scene_res.solve),
        "scene_summary": jsonable(scene_res.summary()),
    }


def _probe_arrays(scene_res, probes, r_eq) -> dict:
    out = {f"probe_{k}": v for k, v in probes.arrays().items()}
    out.update({"probe_nodes": scene_res.probe_nodes, "probe_r_equilibrium": r_eq,
                "probe_positions": np.asarray(scene_res.positions)[scene_res.probe_nodes],
                "probe_reference_positions": scene_res.network.positions[scene_res.probe_nodes]})
    return out


def _decay_fields(metrics, lame_decay, linear_decay) -> dict:
    d = metrics["decay_true"]
    return {"decay_exponent": d["p"], "decay_exponent_ci": d["p_ci"],
            "decay_exponent_power_plus_constant": d["p_power_plus_constant"],
            "decay_exponent_power_plus_constant_ci": d["p_power_plus_constant_ci"],
            "decay_exponent_nsim": metrics["decay_nsim"]["p"], "decay_exponent_nsim_ci": metrics["decay_nsim"]["p_ci"],
            "decay_exponent_equilibrium_frame": metrics.get("decay_true_equilibrium", {}).get("p"),
            "decay_exponent_lame": lame_decay["p"],
            "decay_exponent_lame_power_plus_constant": lame_decay["p_power_plus_constant"],
            "decay_exponent_linear_control": None if linear_decay is None else linear_decay["p"],
            "decay_exponent_linear_control_ci": None if linear_decay is None else linear_decay["p_ci"],
            "frame": "reference positions for r (equilibrium-frame exponent beside it); stress projected on the "
                     "probe direction towards the centre in the equilibrium configuration"}


def _lame_decay(r, cell_radius, radius, contraction, k0, edges):
    from .nsim3d import binned_decay, lame_sphere
    lame = lame_sphere(cell_radius, radius, contraction, k0=k0)
    d = binned_decay(r, lame.sigma_rr(r), bins=edges, n_boot=0)
    out = d.to_dict()
    out["lame"] = lame.to_dict()
    return out


def _edges(r, bins=8):
    r = np.asarray(r, dtype=float)
    r = r[np.isfinite(r) & (r > 0)]
    if len(r) < 2:
        return np.array([1.0, 2.0])
    return np.geomspace(float(np.min(r)), float(np.max(r)) * (1 + 1e-9), bins + 1)


def run_homogeneous_prestrain(p: dict, law, seed: int, cache_dir, timings, workers: int = 1) -> tuple:
    from .nsim3d import infer_probes, log_regression, max_local_residual, nsim_metrics, within_factor
    with _calibrations(law, p, seed, cache_dir, timings, workers) as cals:
        t0 = time.perf_counter()
        series = homogeneous_prestrain_series(list(p["prestrains"]), radius=p["radius"], law=law,
                                              fiber_length=p["fiber_length"], seed=seed, probes=p["probes"],
                                              margin=p["margin"])
        timings["scene_s"] = round(time.perf_counter() - t0, 3)
        ref, mac, cal, cal_t = cals.result()
    ok_runs = [s for s in series if s.success]
    k = np.concatenate([s.k_lin for s in ok_runs]) if ok_runs else np.zeros(0)
    sig = np.concatenate([s.stress for s in ok_runs]) if ok_runs else np.zeros(0)
    r = np.concatenate([s.distance for s in ok_runs]) if ok_runs else np.zeros(0)
    strain = np.concatenate([np.full(len(s.k_lin), s.params["strain"]) for s in ok_runs]) if ok_runs else np.zeros(0)
    if not ok_runs:
        flags = sorted({f for s in series for f in s.flags})
        return (False, "; ".join(["no prestrain converged to a physical equilibrium", *flags]),
                {"solver": [_solver_dict(s.solve) for s in series], "flags": flags}, {}, None)
    probes = infer_probes(r, k, sig, ref, cal, law=law, theory_calibration=cal_t)
    metrics = nsim_metrics(probes, decay=False)
    ok = (probes.flag == "ok") & (sig > 0)
    # SI Fig. 6d: proportionality at large stress -- the upper half of the true stresses carrying NSIM
    big = ok & (sig >= np.median(sig[ok])) if ok.any() else ok
    ratio = probes.sigma_nsim[big] / sig[big]
    pref = float(np.exp(np.mean(np.log(ratio)))) if big.sum() else math.nan
    pref_err = float(np.std(np.log(ratio), ddof=1) / math.sqrt(big.sum())) if big.sum() > 1 else math.nan
    reg_big = log_regression(sig[big], probes.sigma_nsim[big]).to_dict()
    loc = []
    for s in ok_runs:
        bnd_fixed = s.network.shell
        e = SpringEnergy(s.network, law)
        loc.append(max_local_residual(e, s.positions, bnd_fixed))
    res = _common_results(ok_runs[-1], probes, metrics, ref, mac, cal, cal_t, float(max(loc)))
    res["solver"] = [_solver_dict(s.solve) for s in series]
    res["scene_summary"] = [jsonable(s.summary()) for s in series]
    res["max_bond_force"] = float(max(s.solve.max_bond_force for s in ok_runs))
    res.update({"proportionality_prefactor": pref, "proportionality_prefactor_log_err": pref_err,
                "regression_large_stress": reg_big, "within_factor_2_large_stress":
                within_factor(probes.sigma_nsim[big], sig[big]).to_dict(),
                "prestrains_converged": int(len(ok_runs)), "prestrains": list(p["prestrains"])})
    for key in ("decay_exponent", "decay_exponent_ci", "decay_exponent_lame", "decay_exponent_power_plus_constant"):
        res[key] = None
    arrays = {f"probe_{k_}": v for k_, v in probes.arrays().items()}
    arrays["probe_strain"] = strain
    cover = _coverage_flag(probes.flag)
    res["flags"] = sorted({f for s in series for f in s.flags}) + ([cover] if cover else [])
    success = len(ok_runs) == len(series) and cal.success and not cover
    msg = "; ".join([f"{len(ok_runs)}/{len(series)} prestrains converged", *res["flags"],
                     f"a = {cal.a_Pa_per_pN:.3g}; NSIM/true at large stress {pref:.3g}"])
    return success, msg, res, arrays, ok_runs[-1]


def _linear_control(p: dict, law, timings: dict, run, decay_points, edges) -> tuple:
    """The same scene with linear springs of the law's k0 (``run(law)``), when the preset asks:
    ``(result or None, summary dict or None)``; its decay is fitted over ``edges`` on the points
    ``decay_points(result) -> (r, sigma)``."""
    from nsim_theory import as_law
    from .nsim3d import binned_decay
    if not p.get("linear_control"):
        return None, None
    t1 = time.perf_counter()
    log.info("linear-spring control: relaxing and probing")
    lin = run(as_law(f"{law.k0!r}*x"))
    timings["linear_control_s"] = round(time.perf_counter() - t1, 3)
    out = {"success": lin.success, "message": lin.message, "flags": list(lin.flags), "max_bond_strain":
           lin.max_bond_strain, "solver": _solver_dict(lin.solve)}
    if lin.solve.success:       # a flagged control still gives its decay, with its flags beside it
        out["decay"] = binned_decay(*decay_points(lin), bins=edges).to_dict()
    return lin, out


#: a scene whose probes lie beyond the stiffest reference point in a larger fraction than this
#: cannot check NSIM (measured: the pinned sphere at cell strain 0.30 sent 45 % there, at 0.37
#: 90 %; docs/nsim3d.md)
MAX_BEYOND_REFERENCE = 0.5


def _coverage_flag(flags: np.ndarray) -> str | None:
    """Why the probes cannot check NSIM (most of them stiffer than the reference reaches), or None."""
    flags = np.asarray(flags).astype(str)
    beyond = int(np.sum(flags == "beyond_reference"))
    if len(flags) and beyond > MAX_BEYOND_REFERENCE * len(flags):
        return (f"NSIM has no answer at {beyond} of {len(flags)} probes (stiffer than the reference curve reaches): "
                f"the cell strains the network beyond the reference; shrink the cell or the contraction, or raise R")
    return None


def _cell_outcome(sc: SceneResult, cal, res: dict, arrays: dict, lin) -> tuple:
    """A cell scene's (success, message, results, arrays, scene): the linear control's stress
    joins the arrays; success needs the scene, the calibration and probes NSIM can answer."""
    if lin is not None and lin.solve.success:
        arrays["linear_stress"] = lin.stress
        arrays["linear_r"] = lin.distance
    cover = _coverage_flag(arrays.get("probe_flag", ()))
    if cover:
        res["flags"] = list(res.get("flags", [])) + [cover]
    msg = "; ".join([sc.message, *([cover] if cover else []), f"a = {cal.a_Pa_per_pN:.3g} ({cal.status})"])
    return sc.success and cal.success and not cover, msg, res, arrays, sc


def run_pinned_sphere(p: dict, law, seed: int, cache_dir, timings, workers: int = 1) -> tuple:
    from .nsim3d import infer_probes, max_local_residual, nsim_metrics
    with _calibrations(law, p, seed, cache_dir, timings, workers) as cals:
        t0 = time.perf_counter()
        net = fcc_sphere(p["radius"], fiber_length=p["fiber_length"], seed=seed)
        kw = dict(cell_radius=p["cell_radius"], fiber_length=p["fiber_length"], seed=seed, probes=p["probes"],
                  margin=p["margin"], network=net, probe_spacing="log")
        log.info("cell scene R = %g (%d nodes): relaxing and probing", p["radius"], net.n_nodes)
        sc = pinned_sphere(p["radius"], p["contraction"], law=law, **kw)
        timings["scene_s"] = round(time.perf_counter() - t0, 3)
        timings.update(_scene_timings(sc))
        edges = _edges(sc.distance)
        lin, lin_dict = _linear_control(p, law, timings, lambda k_law: pinned_sphere(
            p["radius"], p["contraction"], law=k_law, **kw), lambda r: (r.distance, r.stress), edges)
        ref, mac, cal, cal_t = cals.result()
    x = np.asarray(sc.positions)
    r_eq = np.linalg.norm(x[sc.probe_nodes], axis=1)
    probes = infer_probes(sc.distance, sc.k_lin, sc.stress, ref, cal, law=law, theory_calibration=cal_t)
    metrics = nsim_metrics(probes, r_eq=r_eq)
    lame = _lame_decay(sc.distance, p["cell_radius"], net.radius, p["contraction"], law.k0, edges)
    fixed = contracted_ball(net, p["cell_radius"], p["contraction"]).fixed
    loc = max_local_residual(SpringEnergy(net, law), x, fixed)
    res = _common_results(sc, probes, metrics, ref, mac, cal, cal_t, loc)
    res.update(_decay_fields(metrics, lame, None if lin_dict is None else lin_dict.get("decay")))
    res["lame"] = lame
    res["linear_control"] = lin_dict
    res["linear_control_flags"] = None if lin_dict is None else lin_dict["flags"]
    arrays = _probe_arrays(sc, probes, r_eq)
    return _cell_outcome(sc, cal, res, arrays, lin)


def run_ellipsoid_cell(p: dict, law, seed: int, cache_dir, timings, workers: int = 1) -> tuple:
    from .nsim3d import infer_probes, max_local_residual, nsim_metrics, binned_decay
    with _calibrations(law, p, seed, cache_dir, timings, workers) as cals:
        t0 = time.perf_counter()
        net = fcc_sphere(p["radius"], fiber_length=p["fiber_length"], seed=seed)
        count = int(p["probes"])
        kw = dict(semi_axes=tuple(p["semi_axes"]), fiber_length=p["fiber_length"], seed=seed,
                  probes=count if count >= 0 else -1, margin=p["margin"], network=net, whole_plane=count < 0)
        log.info("cell scene R = %g (%d nodes): relaxing and probing", p["radius"], net.n_nodes)
        sc = ellipsoid_cell(p["radius"], p["contraction"], law=law, baseline=bool(p.get("baseline")), **kw)
        timings["scene_s"] = round(time.perf_counter() - t0, 3)
        timings.update(_scene_timings(sc))
        # Fig. 3f: the decay along the contraction axis (the "along" cone, where the stress is tensile);
        # the whole plane mixes compressed (perpendicular) and stretched probes
        along = sc.probe_class == "along"
        if along.sum() < 6:
            along = np.ones(len(sc.probe_class), dtype=bool)
        edges = _edges(sc.distance[along])
        lin, lin_dict = _linear_control(p, law, timings, lambda k_law: ellipsoid_cell(
            p["radius"], p["contraction"], law=k_law, **kw), lambda r: (r.distance[along], r.stress[along]), edges)
        ref, mac, cal, cal_t = cals.result()
    x = np.asarray(sc.positions)
    center = sc.body.translation + np.zeros(3)
    r_eq = np.linalg.norm(x[sc.probe_nodes] - center, axis=1)
    probes = infer_probes(sc.distance, sc.k_lin, sc.stress, ref, cal, law=law, theory_calibration=cal_t)
    metrics = nsim_metrics(probes, decay=False)
    ok = probes.flag == "ok"
    metrics["decay_true"] = binned_decay(sc.distance[along], sc.stress[along], bins=edges).to_dict()
    metrics["decay_nsim"] = binned_decay(sc.distance[along & ok], probes.sigma_nsim[along & ok], bins=edges).to_dict()
    metrics["decay_true_equilibrium"] = binned_decay(r_eq[along], sc.stress[along],
                                                     bins=_edges(r_eq[along])).to_dict()
    metrics["decay_whole_plane"] = binned_decay(sc.distance, sc.stress, bins=_edges(sc.distance)).to_dict()
    metrics["decay_probes"] = "along the long axis past the tips (within 30 degrees of it, seen from the tip)" if along.sum() < len(along) else "all"
    # Lamé of the same clamped shell: the shape of A + B/r^3 over these bins depends only on R, K/G
    lame = _lame_decay(sc.distance[along], float(np.prod(p["semi_axes"]) ** (1 / 3)), net.radius,
                       p["contraction"] / 3.0, law.k0, edges)
    fixed = net.shell.copy()
    fixed[sc.body_index] = True
    be_inner = BodyEnergy(SpringEnergy(net, law), ellipsoid_body(net, p["semi_axes"],
                                                                  contraction=p["contraction"])).inner
    loc = max_local_residual(be_inner, x, fixed)
    res = _common_results(sc, probes, metrics, ref, mac, cal, cal_t, loc)
    res.update(_decay_fields(metrics, lame, None if lin_dict is None else lin_dict.get("decay")))
    res["decay_exponent_whole_plane"] = metrics["decay_whole_plane"]["p"]
    res["lame"] = lame
    res["linear_control"] = lin_dict
    res["linear_control_flags"] = None if lin_dict is None else lin_dict["flags"]
    # Fig. 3c: stiffening k_lin / k0 at the probes nearest the cell, along and across its axis
    for name, key in (("along", "stiffening_parallel"), ("perpendicular", "stiffening_perpendicular")):
        sel = np.nonzero((sc.probe_class == name) & np.isfinite(sc.k_lin))[0]
        near = sel[np.argsort(sc.distance[sel])[:3]]
        res[key] = float(np.median(sc.k_lin[near]) / ref.k0) if len(near) else None
        if sc.k_lin_baseline is not None and len(near):
            res[key + "_control"] = float(np.median(sc.k_lin_baseline[near]) / ref.k0)
        res[key + "_distance"] = [float(v) for v in sc.distance[near]]
        dec = binned_decay(sc.distance[sel], sc.stress[sel], bins=6, n_boot=200).to_dict() if len(sel) >= 6 else None
        res[f"decay_{name}"] = dec
    b = sc.body
    res.update({"body_force_residual": b.relative_force, "body_torque_residual": b.relative_torque})
    arrays = _probe_arrays(sc, probes, r_eq)
    arrays["probe_class"] = sc.probe_class
    if sc.k_lin_baseline is not None:
        arrays["probe_k_lin_baseline"] = sc.k_lin_baseline
    return _cell_outcome(sc, cal, res, arrays, lin)


def run_reference_curve(p: dict, law, seed: int, cache_dir, timings, workers: int = 1) -> tuple:
    from .nsim3d import theory_reference
    seeds = tuple(range(1000, 1000 + int(p["realisations"])))
    ref = _cached_reference(law, p["radius"], p["fiber_length"], seeds, cache_dir, timings, workers,
                            rule=_reference_rule(p))
    th = theory_reference(law, ref.k0)
    res = {"reference": ref.to_dict(), "k0": ref.k0, "k0_err": ref.k0_err, "k0_spread": ref.k0_spread,
           "forces_reached_by_all": int(np.sum(ref.n_curves == len(ref.seeds))),
           "realisations_used": len(ref.seeds), "realisations_per_force": ref.n_curves.tolist(),
           "max_log_sem": float(np.nanmax(ref.log_sem)) if np.isfinite(ref.log_sem).any() else None,
           "max_log_spread": float(np.nanmax(ref.log_spread)) if np.isfinite(ref.log_spread).any() else None}
    arrays = {f"reference_{k}": v for k, v in ref.arrays().items()}
    arrays["theory_force"], arrays["theory_k_nl"] = th.force_pN, th.k_nl_pN_per_um
    return ref.success, ref.message, res, arrays, None


def run_macro_calibration(p: dict, law, seed: int, cache_dir, timings, workers: int = 1) -> tuple:
    from .nsim3d import GEOMETRIES, calibrate_3d
    from .stress import fcc_affine_stress, project_strain
    from .nsim3d import strain_tensor
    res, arrays, ok = {"geometries": {}}, {}, True
    seeds = tuple(range(1000, 1000 + int(p["realisations"])))        # >= 2: _validate
    with ReferenceBeside(law, p.get("reference_radius", 12.0), p["fiber_length"], seeds, cache_dir, timings,
                         workers, _reference_rule(p)) as pending:
        macs = {geo: _cached_macro(law, p["box"], p["fiber_length"], p["strains"], geo, seed, cache_dir, timings,
                                   key=f"macro_{geo}") for geo in GEOMETRIES}
        ref = pending.result()
    for geo, mac in macs.items():
        d = mac.to_dict()
        aff = np.array([project_strain(fcc_affine_stress(law, np.eye(3) + strain_tensor(geo, g)),
                                       strain_tensor(geo)) for g in mac.strains])
        d["affine_undiluted_stress"] = aff.tolist()
        d["calibration"] = _calibration_dict(calibrate_3d(ref, mac))
        res["geometries"][geo] = d
        ok &= mac.success
        arrays[f"{geo}_strain"], arrays[f"{geo}_stress"] = mac.strains, mac.stress
        arrays[f"{geo}_affine"] = aff
        try:
            m = mac.to_macro_curve()
            arrays[f"{geo}_K"], arrays[f"{geo}_K_stress"] = m.K_Pa, m.stress_Pa
        except NsimError:
            pass
    res["calibration_a"] = {g: res["geometries"][g]["calibration"]["a"] for g in GEOMETRIES}
    arrays["reference_forces"], arrays["reference_k_nl"] = ref.forces, ref.k_nl
    arrays["reference_k0"] = np.array([ref.k0])
    res["K0"] = {g: res["geometries"][g].get("K0") for g in GEOMETRIES}
    return ok, "; ".join(res["geometries"][g]["message"] for g in GEOMETRIES), res, arrays, None


def _validate(p: dict) -> None:
    """Refuse bad parameters before the (long) reference and calibration run: the scene's own
    geometry checks (:mod:`lattice.scene_checks`) on the preset's values."""
    for key in ("radius", "reference_radius"):
        if key in p and not p[key] >= 2:
            raise DomainError(f"{key} must be >= 2 lattice units, got {p[key]!r}")
        if key in p:
            check_sphere_fits(p[key])       # before a reference runs for minutes beside it
    if "cell_radius" in p:
        check_pinned_sphere(p["radius"], p["contraction"], p["cell_radius"], margin=p["margin"], probes=p["probes"])
    elif "semi_axes" in p:
        check_ellipsoid_cell(p["radius"], p["contraction"], p["semi_axes"], margin=p["margin"], probes=p["probes"])
    for strain in p.get("prestrains", ()):
        check_prestrain(p["radius"], strain, margin=p["margin"], probes=p["probes"])
    for key in ("box", "realisations", "strains"):
        if key in p and not (math.isfinite(p[key]) and int(p[key]) == p[key] and p[key] >= (2 if key != "strains" else 8)):
            raise DomainError(f"{key} must be an integer >= {2 if key != 'strains' else 8}, got {p[key]!r}")
    if "box" in p:
        check_box_fits(p["box"])
    if "mu" in p and not p["mu"] > 0:
        raise DomainError(f"mu must be positive, got {p['mu']!r}")
    if "reference_target" in p and not (math.isfinite(p["reference_target"]) and p["reference_target"] >= 0):
        raise DomainError(f"reference_target must be a number >= 0 (0: every realisation runs every force), "
                          f"got {p['reference_target']!r}")


RUNNERS = {"homogeneous-prestrain": run_homogeneous_prestrain, "pinned-sphere": run_pinned_sphere,
           "ellipsoid-cell": run_ellipsoid_cell, "reference-curve": run_reference_curve,
           "macro-calibration": run_macro_calibration}


def run_scene(name: str, preset: str = "default", *, law=None, params: dict | None = None, seed: int = 0,
              cache_dir: str | Path | None = None, domain: tuple[float, float] | None = None,
              workers: int = 1) -> SceneRun:
    """Run one NSIM scene at a preset: build, relax, probe, infer, compare with the truth and
    the controls. ``law``: a Law, catalog name or expression (default exp(mu x) - 1), restricted
    to ``domain`` (lo, hi) when given (default: its natural domain);
    ``params`` override preset keys (others are the law's parameters); reference curves and
    calibrations are read from / written to ``cache_dir`` (keyed by law, parameters, seeds);
    ``workers`` > 1 computes the reference's realisations on a process pool (the fixed count
    gives the same numbers for any ``workers``; the adaptive rule adds them ``workers`` at a time)."""
    if name not in RUNNERS:
        raise DomainError(f"unknown scene {name!r}; scenes: {', '.join(RUNNERS)}")
    t0 = time.perf_counter()
    p, law_params = preset_params(name, preset, params)
    _validate(p)
    if not (int(workers) == workers and workers >= 1):
        raise DomainError(f"workers must be an integer >= 1, got {workers!r}")
    check_seed(seed, DomainError)
    if law is not None and params and "mu" in params:     # an explicit mu belongs to the given law
        law_params = dict(law_params, mu=params["mu"])
    the_law = _scene_law(law, p.get("mu", 50.0), law_params, domain)
    from .nsim3d import theory_reference        # every scene has a reference: a softening law, which
    theory_reference(the_law, 1.0, points=40)   # NSIM cannot read, is refused before the long run
    timings: dict = {}
    success, message, results, arrays, scene = RUNNERS[name](p, the_law, int(seed), cache_dir, timings, int(workers))
    p = dict(p, law=str(the_law.f), law_name=the_law.name)
    return SceneRun(name, preset, p, int(seed), bool(success), message, results, arrays,
                    time.perf_counter() - t0, timings, scene)
