"""The paper's 3D scenes (SI §3.1 homogeneous prestrain, SI §3.2 pinned sphere, Fig. 3's rigid
ellipsoidal cell with force and torque balance).

Each scene builds its network, applies its boundary, minimises, then measures the linear
stiffness ``k_lin`` (linear response) and the local stress at interior probe nodes, and
returns one frozen :class:`lattice.scenes.results.SceneResult`.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Callable

import numpy as np

from nsim_theory.errors import ConvergenceError, DomainError

from ..measure import directions_to_center, linear_stiffness, local_stress, project
from ..network import (AXIS_111, BodyEnergy, Network, SpringEnergy, contracted_ball, ellipsoid_body,
                       fcc_sphere, fixed_shell, prestrain_111, radial_guess)
from ..solve import IterationInfo, MinimizeResult, affine_step, continuation, minimize, relax_body
from .checks import (check_ellipsoid_cell, check_pinned_sphere, check_prestrain, max_bond_strain,
                     physical_flags)
from .results import BodySceneResult, SceneResult

__all__ = ["homogeneous_prestrain", "homogeneous_prestrain_series", "pinned_sphere", "ellipsoid_cell"]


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
    try:
        res = linear_stiffness(energy, x, fixed, nodes, directions)
        timings["probes_method"] = getattr(res, "method", "")
        if getattr(res, "fallback", ""):
            timings["probes_fallback"] = res.fallback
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


def _sphere_radius(network, radius: float) -> float:
    """The radius a scene's geometry is checked at: a given network's own, else the one asked for."""
    return network.radius if network is not None and network.radius else radius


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

    A strain whose solve fails is retried (:func:`lattice.solve.affine_step`: halved strain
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
    of freedom are relaxed together (:func:`lattice.solve.relax_body`). Probes: ``probes``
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
