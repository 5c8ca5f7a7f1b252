"""VTK export of a deformed network for ParaView (through meshio).

Points are the nodes at their deformed positions, cells are the bonds as lines.

Point data: ``displacement`` (deformed minus reference), ``k_lin`` (NaN where not probed),
``probe_direction`` (zero where not probed), ``stress`` (local stress tensor, 3x3 as 9
components; :func:`lattice.measure.local_stress`), ``sigma_rr`` (``e_r . stress . e_r`` with
``e_r`` the unit vector from ``center`` to the deformed node), ``force`` (minus the energy
gradient: the residual at free nodes, the reaction at fixed ones), ``residual`` (its norm at
free nodes, NaN at fixed and body nodes), ``fixed``, ``shell`` and ``body`` (0/1 flags).

Cell data: ``tension`` (NaN for bonds inside the rigid body: they are not springs),
``extension`` (length minus the rest length 1), ``length`` and ``body_bond`` (0/1).
In a periodic network a bond that crosses the box is drawn between its two nodes (across
the box); its ``length`` and ``tension`` are those of the periodic image.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from nsim_theory.errors import DomainError

from ..measure import local_stress
from ..network import Network, SpringEnergy, contracted_ball

__all__ = ["write_vtk", "write_scene_vtk", "read_vtk"]


def _as_energy(network: Network, energy: Any) -> SpringEnergy:
    if isinstance(energy, SpringEnergy):
        if energy.network is not network and energy.network.n_bonds != network.n_bonds:
            raise DomainError("the energy belongs to another network")
        return energy
    full = getattr(energy, "full", None)      # a BodyEnergy: its whole-network energy
    if isinstance(full, SpringEnergy):
        return full
    return SpringEnergy(network, energy)      # a Law, catalog name or expression


def write_vtk(path: str | os.PathLike, network: Network, positions: np.ndarray, energy: Any, *,
              fixed: np.ndarray | None = None, probe_nodes: np.ndarray | None = None,
              k_lin: np.ndarray | None = None, probe_directions: np.ndarray | None = None,
              body_nodes: np.ndarray | None = None, center: np.ndarray | None = None) -> Path:
    """Write ``network`` at ``positions`` to ``path`` (``.vtu`` recommended; any meshio VTK
    format by suffix) with the fields of the module docstring, atomically.

    ``energy`` is the network's :class:`SpringEnergy` (or a BodyEnergy, or a law to build
    one); ``fixed`` the nodes held by the boundary (default the network's shell);
    ``k_lin`` the values at ``probe_nodes``; ``body_nodes`` the nodes of a rigid body (its
    internal bonds carry no tension, its nodes no residual); ``center`` the origin of
    ``sigma_rr`` (default the origin, the scenes' centre).
    """
    import meshio

    from nsim_theory.atomic import write_atomic
    path = Path(path)
    x = np.asarray(positions, dtype=float)
    n = network.n_nodes
    if x.shape != (n, 3):
        raise DomainError(f"positions must be ({n}, 3), got {x.shape}")
    energy = _as_energy(network, energy)
    bonds = np.asarray(network.bonds, dtype=np.int64)
    body = np.zeros(n, dtype=bool)
    if body_nodes is not None:
        body[np.asarray(body_nodes, dtype=np.int64)] = True
    in_body = body[bonds[:, 0]] & body[bonds[:, 1]]
    if fixed is None:
        fixed = network.shell if network.shell is not None else np.zeros(n, dtype=bool)
    fixed = np.asarray(fixed, dtype=bool)
    if fixed.shape != (n,):
        raise DomainError(f"fixed must be a mask of {n} nodes, got shape {fixed.shape}")

    d = energy.bond_vectors(x)
    length = np.linalg.norm(d, axis=1)
    tension = energy.tension(x)
    tension = np.where(in_body, np.nan, tension)
    springs = energy if not in_body.any() else SpringEnergy(replace(network, bonds=np.ascontiguousarray(bonds[~in_body])),
                                                          energy.law)
    stress = local_stress(springs, x)
    force = -np.asarray(springs.gradient(x))
    residual = np.where(fixed | body, np.nan, np.linalg.norm(force, axis=1))
    c = np.zeros(3) if center is None else np.asarray(center, dtype=float)
    rel = x - c
    r = np.linalg.norm(rel, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        e = rel / r[:, None]
    sigma_rr = np.where(r > 0, np.einsum("ki,kij,kj->k", e, stress, e), np.nan)
    k = np.full(n, np.nan)
    pdir = np.zeros((n, 3))
    if probe_nodes is not None and len(probe_nodes):
        nodes = np.asarray(probe_nodes, dtype=np.int64)
        if k_lin is not None:
            k[nodes] = np.asarray(k_lin, dtype=float)
        if probe_directions is not None:
            pdir[nodes] = np.asarray(probe_directions, dtype=float)
    shell = network.shell if network.shell is not None else np.zeros(n, dtype=bool)
    point_data = {"displacement": x - network.positions, "k_lin": k, "probe_direction": pdir,
                  "stress": stress.reshape(n, 9), "sigma_rr": sigma_rr, "force": force, "residual": residual,
                  "fixed": fixed.astype(np.uint8), "shell": np.asarray(shell).astype(np.uint8),
                  "body": body.astype(np.uint8)}
    cell_data = {"tension": [tension], "extension": [length - 1.0], "length": [length],
                 "body_bond": [in_body.astype(np.uint8)]}
    mesh = meshio.Mesh(x, [("line", bonds)], point_data=point_data, cell_data=cell_data)
    suffix = path.suffix.lower() or ".vtu"
    fmt = {".vtu": "vtu", ".vtk": "vtk"}.get(suffix)
    if fmt is None:
        raise DomainError(f"write_vtk writes .vtu or .vtk, got {path.name!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    # meshio writes to a path; write beside the target, then move it in place atomically
    tmp = path.with_name(f".{path.name}.partial{suffix}")
    try:
        meshio.write(tmp, mesh, file_format=fmt)
        write_atomic(path, tmp.read_bytes())
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_scene_vtk(path: str | os.PathLike, result: Any, *, energy: Any = None,
                    fixed: np.ndarray | None = None) -> Path:
    """:func:`write_vtk` of a :class:`lattice.scenes.SceneResult` (what ``nsim scene run
    --out`` writes). The energy is rebuilt from ``result.params["law"]`` unless the result
    carries ``energy`` or one is given; the fixed nodes are ``result.fixed`` where present,
    else the scene's boundary (the shell, plus the contracted ball of a pinned sphere)."""
    net = result.network
    energy = energy if energy is not None else getattr(result, "energy", None) or result.params["law"]
    if fixed is None:
        fixed = getattr(result, "fixed", None)
    if fixed is None:
        fixed = net.shell.copy() if net.shell is not None else np.zeros(net.n_nodes, dtype=bool)
        if result.scene == "pinned-sphere":
            fixed = fixed | contracted_ball(net, result.params["cell_radius"], result.params["contraction"]).fixed
    body = getattr(result, "body_index", None)
    body = np.asarray(body) if body is not None and len(body) else None
    x = np.asarray(result.positions)
    center = x[body].mean(axis=0) if body is not None else None
    return write_vtk(path, net, x, energy, fixed=fixed, probe_nodes=result.probe_nodes, k_lin=result.k_lin,
                     probe_directions=result.probe_directions, body_nodes=body, center=center)


def read_vtk(path: str | os.PathLike):
    """The meshio mesh of a file written by :func:`write_vtk` (``stress`` back as ``(N, 3, 3)``
    in ``mesh.point_data["stress_tensor"]``)."""
    import meshio
    mesh = meshio.read(path)
    s = mesh.point_data.get("stress")
    if s is not None:
        mesh.point_data["stress_tensor"] = np.asarray(s).reshape(-1, 3, 3)
    return mesh
