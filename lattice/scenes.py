"""The paper's 3D experiments end to end (SI §3.1 homogeneous prestrain, SI §3.2 pinned sphere,
Fig. 3's rigid ellipsoidal cell with force and torque balance).

Each scene builds its network, applies its boundary, minimises, then measures the linear
stiffness ``k_lin`` (linear response) and the local stress at interior probe nodes, and
returns one frozen :class:`SceneResult`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from nsim_theory.errors import DomainError

from .bodies import BodyEnergy, BodyResult, ellipsoid_body, relax_body
from .boundaries import contracted_ball, fixed_shell, prestrain_111, radial_guess
from .energy import SpringEnergy
from .geometry import Network, fcc_sphere
from .paths import affine_step
from .probes import directions_to_center, linear_stiffness
from .solver import ContinuationResult, IterationInfo, MinimizeResult, continuation, minimize
from .stress import local_stress, project

__all__ = ["SceneResult", "BodySceneResult", "homogeneous_prestrain", "homogeneous_prestrain_series",
           "pinned_sphere", "ellipsoid_cell", "SCENES"]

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

    @property
    def success(self) -> bool:
        return bool(self.solve.success)

    def summary(self) -> dict:
        """The JSON object of ``nsim scene run --json``."""
        s = self.solve.summary()
        res = self.solve.result if isinstance(self.solve, ContinuationResult) else self.solve
        out = {"scene": self.scene, "params": self.params, "nodes": self.network.n_nodes,
               "bonds": self.network.n_bonds, "wall_s": round(self.wall_s, 3),
               "success": s["success"], "status": s["status"], "message": s["message"],
               "iterations": s["iterations"], "energy": s["energy"], "max_residual": res.max_residual,
               "max_bond_force": res.max_bond_force, "relative_residual": res.relative_residual,
               "cg_iterations": s.get("cg_iterations"), "network": self.network.summary(),
               "timings": dict(self.timings), "solver_timings": res.timings,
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


def _measure(energy, x, fixed, nodes, directions, timings) -> tuple[np.ndarray, np.ndarray]:
    if len(nodes) == 0:
        return np.zeros(0), np.zeros(0)
    t0 = time.perf_counter()
    k = linear_stiffness(energy, x, fixed, nodes, directions).k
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


def _check_contraction(contraction):
    if not 0.0 <= contraction < 1.0:
        raise DomainError(f"contraction is a fraction in [0, 1), got {contraction!r}")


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
                       r[nodes], time.perf_counter() - t0, timings)


def homogeneous_prestrain_series(strains, radius: float = 15.5, **kwargs) -> list[SceneResult]:
    """The prestrain series of SI Fig. 6: one network, increasing strains, each solve
    starting from the previous equilibrium mapped affinely to the new boundary."""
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
        if not res.success:     # retry: halved strain increments from the last equilibrium, then from rest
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
                  network: Network | None = None) -> SceneResult:
    """SI §3.2 as a pinned sphere: nodes within ``cell_radius`` held at positions shrunk by
    ``contraction`` (0.55 = 55 %), the shell fixed, the rest relaxed by load continuation
    (``steps`` initial load steps, default one per 15 % of contraction; the first guess is
    the linear-elastic radial field). Probes: ``k_lin`` towards the centre and the local
    radial stress at random nodes between the cell and ``margin`` from the shell.
    """
    _check_common(radius, mu, fiber_length, probes)
    _check_contraction(contraction)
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
    nodes = _pick(rng, np.nonzero(~bnd.fixed & (r > cell_radius + 1) & (r < net.radius - margin))[0], probes)
    dirs = directions_to_center(res.positions, nodes)
    k, sig = _measure(energy, res.positions, bnd.fixed, nodes, dirs, timings) if res.success else \
        (np.full(len(nodes), np.nan), np.full(len(nodes), np.nan))
    params = {"radius": float(net.radius), "contraction": contraction, "cell_radius": cell_radius, "mu": mu,
              "fiber_length": net.fiber_length, "seed": seed, "law": str(energy.law.f), "rtol": rtol,
              "initial_steps": steps}
    return SceneResult("pinned-sphere", params, net, res, res.positions, nodes, dirs, k, sig, r[nodes],
                       time.perf_counter() - t0, timings)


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
                  normal: np.ndarray, cone_deg: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """Free nodes in the plane through the body centre with ``normal`` (it contains the long
    axis), outside the body and farther than ``margin`` from the shell, within ``cone_deg`` of
    the long axis ("along") or of the perpendicular in that plane ("perpendicular"); ``count``
    per class spread evenly in distance (all of them for ``count < 0``)."""
    rel = net.positions - body.center
    dist = np.linalg.norm(rel, axis=1)
    loc = rel @ body.frame / body.semi_axes
    rho = np.sqrt(np.einsum("ij,ij->i", loc, loc))
    ok = free & (np.abs(rel @ normal) < 0.3) & (rho > 1.0) & (np.linalg.norm(net.positions, axis=1)
                                                               < net.radius - margin)
    cos = np.abs(rel @ body.axis) / np.maximum(dist, 1e-300)
    nodes, classes = [], []
    for name, sel in (("along", cos >= math.cos(math.radians(cone_deg))),
                      ("perpendicular", cos <= math.sin(math.radians(cone_deg)))):
        cand = np.nonzero(ok & sel)[0]
        cand = cand[np.argsort(dist[cand], kind="stable")]
        if count >= 0 and len(cand) > count:
            cand = cand[np.unique(np.round(np.linspace(0, len(cand) - 1, count)).astype(int))] if count else cand[:0]
        nodes.append(cand)
        classes.append(np.full(len(cand), name))
    return np.concatenate(nodes).astype(np.int64), np.concatenate(classes)


def ellipsoid_cell(radius: float = 15.5, contraction: float = 0.5, *, semi_axes=(7.1, 1.4, 1.4),
                   axis=(1.0, 1.0, 1.0), mu: float = 50.0, fiber_length: int | None = 10, seed: int = 0,
                   steps: int | None = None, probes: int = 4, margin: float = 5.0, rtol: float = 1e-8,
                   baseline: bool = False, law=None,
                   callback: Callable[[float, MinimizeResult], None] | None = None,
                   network: Network | None = None) -> BodySceneResult:
    """Fig. 3: a rigid ellipsoidal cell contracted along its long axis, force and torque balanced.

    The nodes inside the ellipsoid (``semi_axes``, long axis along ``axis``; the paper's cell
    is 14.2 x 2.8 x 2.8 along (111)) move as one rigid body contracted by ``contraction``
    along its long axis; the shell is fixed; the free nodes and the body's six rigid degrees
    of freedom are relaxed together (:func:`lattice.bodies.relax_body`). Probes: ``probes``
    free nodes per class in the plane that contains the long axis (normal ``axis x (1,-1,0)``
    rotated into that plane; (1,-1,0)/sqrt 2 for the (111) axis), along the axis and
    perpendicular to it, ``k_lin`` towards the cell centre; ``baseline`` also measures them
    with no contraction (Fig. 3c's non-contracting cell). The paper's system is
    ``radius=25.5``; the default 15.5 runs in well under a minute.
    """
    _check_common(radius, mu, fiber_length, probes if probes >= 0 else 0)
    _check_contraction(contraction)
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
    nodes, classes = _plane_probes(net, body, free_nodes, probes, margin, normal)
    center = body.center + res.translation
    dirs = directions_to_center(res.positions, nodes, center)
    k = np.full(len(nodes), np.nan)
    sig = np.full(len(nodes), np.nan)
    k_base = None
    if res.success and len(nodes):
        t2 = time.perf_counter()
        k = linear_stiffness(be, res.state, rfixed, nodes, dirs).k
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
    return BodySceneResult("ellipsoid-cell", params, net, res.solve, res.positions, nodes, dirs, k, sig, dist,
                           time.perf_counter() - t0, timings, body=res, probe_class=classes, k_lin_baseline=k_base,
                           body_index=np.array(body.nodes))


#: scene name -> function
SCENES = {"homogeneous-prestrain": homogeneous_prestrain, "pinned-sphere": pinned_sphere,
          "ellipsoid-cell": ellipsoid_cell}
