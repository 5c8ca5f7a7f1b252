"""Local and macroscopic stress of a spring network (tension positive).

For a bond of vector ``d`` (length ``l``) under tension ``f`` the *bond tensor* is
``T = f d (x) d / l``: minus the dipole moment of the pair of forces the bond exerts on
its ends. Then

* local stress at node i: ``sigma_i = (1 / (2 v)) sum over bonds at i of T`` (each bond
  shared by its two ends; ``v`` the volume per node, 1/sqrt(2) for the FCC lattice);
* macroscopic stress (discrete mean stress theorem): ``sigma = (1/V) sum over bonds of T``;
  in equilibrium it equals the boundary virial ``(1/V) sum_boundary x_i (x) t_i`` of the
  forces ``t_i`` that hold the boundary nodes.

For an undeformed-then-affinely-deformed FCC lattice (deformation gradient ``F``) each
node carries six of its twelve bonds, so the exact stress is

    sigma(F) = (1 / (2 v det F)) sum over the 12 neighbours e of f(|F e| - 1) (F e)(F e)^T / |F e|

and its linearisation gives the Cauchy-relation constants of nearest-neighbour central
springs, ``C11 = sqrt(2) k0``, ``C12 = C44 = k0 / sqrt(2)`` (so ``C11 = 2 C12 = 2 C44``).
"""

from __future__ import annotations

import math

import numpy as np

from nsim_theory import Law, as_law
from nsim_theory.errors import DomainError

from ..network import DIRECTIONS, SpringEnergy, VOLUME_PER_NODE

__all__ = ["bond_tensors", "local_stress", "macroscopic_stress", "boundary_stress", "project",
           "project_strain", "fcc_affine_stress", "fcc_elastic_constants", "scalar_stress"]


def bond_tensors(energy: SpringEnergy, x: np.ndarray) -> np.ndarray:
    """``(m, 3, 3)`` tensors ``f d d^T / l`` of every bond."""
    d = energy.bond_vectors(x)
    length = np.linalg.norm(d, axis=1)
    w = energy.tension(x) / length
    return w[:, None, None] * d[:, :, None] * d[:, None, :]


def local_stress(energy: SpringEnergy, x: np.ndarray, *, volume_per_node: float = VOLUME_PER_NODE) -> np.ndarray:
    """``(N, 3, 3)`` local stress tensor at every node (half of each incident bond tensor
    over the volume per node, reference volume by default as in SI §2)."""
    t = bond_tensors(energy, x).reshape(-1, 9)
    inc = abs(energy.incidence_t)
    return (inc @ t).reshape(-1, 3, 3) / (2.0 * volume_per_node)


def macroscopic_stress(energy: SpringEnergy, x: np.ndarray, *, volume: float | None = None) -> np.ndarray:
    """Mean stress ``(1/V) sum_b f d d^T / l``; ``V`` is the current box volume of a
    periodic network (Cauchy stress), else it must be given."""
    if volume is None:
        if energy.box is None:
            raise DomainError("an open network needs its volume for the macroscopic stress")
        volume = abs(float(np.linalg.det(energy.box)))
    if not volume > 0:
        raise DomainError(f"volume must be positive, got {volume!r}")
    return bond_tensors(energy, x).sum(axis=0) / volume


def boundary_stress(energy: SpringEnergy, x: np.ndarray, fixed: np.ndarray, volume: float) -> np.ndarray:
    """Mean stress from the forces holding the fixed nodes: ``(1/V) sum_i x_i (x) t_i``.
    Equal to :func:`macroscopic_stress` when the free nodes are in equilibrium."""
    g = energy.gradient(x)
    fixed = np.asarray(fixed, dtype=bool)
    return x[fixed].T @ g[fixed] / volume


def project(sigma: np.ndarray, direction) -> np.ndarray:
    """Normal stress ``e . sigma . e`` along a unit ``direction`` (one per tensor if (k, 3))."""
    e = np.asarray(direction, dtype=float)
    e = e / np.linalg.norm(e, axis=-1, keepdims=True)
    if e.ndim == 1:
        return np.einsum("...ij,i,j->...", sigma, e, e)
    return np.einsum("kij,ki,kj->k", sigma, e, e)


def project_strain(sigma: np.ndarray, strain: np.ndarray) -> np.ndarray:
    """Scalar stress ``Tr(gamma . sigma) / ||gamma||`` of SI §3.4 for a strain tensor ``gamma``."""
    g = np.asarray(strain, dtype=float)
    norm = np.linalg.norm(g)
    if not norm > 0:
        raise DomainError("the strain tensor must be nonzero")
    return np.einsum("ij,...ji->...", g, sigma) / norm


scalar_stress = project_strain


def _neighbours() -> np.ndarray:
    d = DIRECTIONS.astype(float) / math.sqrt(2.0)
    return np.concatenate([d, -d])


def fcc_affine_stress(law: Law | str, deformation: np.ndarray, **law_params: float) -> np.ndarray:
    """Exact Cauchy stress of an undiluted FCC lattice of nearest-neighbour springs under an
    affine deformation ``F`` (each node: 12 neighbours, every bond shared by two nodes)."""
    law = as_law(law, **law_params)
    f = np.asarray(deformation, dtype=float)
    e = _neighbours() @ f.T
    length = np.linalg.norm(e, axis=1)
    w = np.asarray(law.np.f(length - 1.0), dtype=float) / length
    t = (w[:, None, None] * e[:, :, None] * e[:, None, :]).sum(axis=0)
    return t / (2.0 * VOLUME_PER_NODE * np.linalg.det(f))


def fcc_elastic_constants(k0: float) -> dict[str, float]:
    """Linear elastic constants of the FCC nearest-neighbour central-spring lattice
    (spring stiffness ``k0``, nearest-neighbour distance 1): ``C_ijkl = (1/2v) sum_e k0 e_i e_j e_k e_l``."""
    n = _neighbours()
    c = k0 * np.einsum("ei,ej,ek,el->ijkl", n, n, n, n) / (2.0 * VOLUME_PER_NODE)
    return {"C11": float(c[0, 0, 0, 0]), "C12": float(c[0, 0, 1, 1]), "C44": float(c[0, 1, 0, 1])}
