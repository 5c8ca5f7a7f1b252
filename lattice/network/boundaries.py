"""Boundary conditions: fixed masks, prescribed (affine) positions, deformed periodic boxes.

A boundary is plain data: a boolean mask of fixed nodes and the ``(N, 3)`` positions
whose fixed rows are prescribed (free rows are an initial guess). Deformations are
deformation gradients ``F`` (3x3) acting on reference positions, ``x = F X``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nsim_theory.errors import DomainError

from .geometry import Network

__all__ = ["AXIS_111", "Boundary", "axis_frame", "prestrain_111", "affine", "fixed_shell", "pinned_ball",
           "contracted_ball", "deform_box", "one_pinned_node", "radial_guess"]

#: the unit vector along (111), the axis of the paper's prestrain and of its probes
AXIS_111 = np.ones(3) / np.sqrt(3.0)


@dataclass(frozen=True, eq=False)
class Boundary:
    """Fixed nodes and prescribed positions (free rows: the initial guess)."""

    fixed: np.ndarray
    positions: np.ndarray

    def __post_init__(self) -> None:
        if self.fixed.shape != (self.positions.shape[0],) or self.positions.shape[1:] != (3,):
            raise DomainError("Boundary needs fixed (N,) and positions (N, 3)")
        self.fixed.flags.writeable = False
        self.positions.flags.writeable = False


def axis_frame(direction) -> np.ndarray:
    """A rotation matrix whose first column is the unit vector along ``direction``."""
    d = np.asarray(direction, dtype=float)
    if d.shape != (3,) or not np.linalg.norm(d) > 0:
        raise DomainError(f"direction must be a nonzero 3-vector, got {direction!r}")
    d = d / np.linalg.norm(d)
    helper = np.eye(3)[np.argmin(np.abs(d))]
    q, _ = np.linalg.qr(np.column_stack([d, helper, np.cross(d, helper)]))
    if q[:, 0] @ d < 0:
        q = -q
    if np.linalg.det(q) < 0:
        q[:, 2] = -q[:, 2]
    return q


def prestrain_111(gamma: float, direction=(1.0, 1.0, 1.0)) -> np.ndarray:
    """Deformation gradient ``I + Q diag(gamma, -gamma/2, -gamma/2) Q^T`` of SI Eq. 2,
    the stretch axis along ``direction`` (default the (111) lattice direction)."""
    if not np.isfinite(gamma) or abs(gamma) >= 1.0:
        raise DomainError(f"strain gamma must be finite with |gamma| < 1, got {gamma!r}")
    q = axis_frame(direction)
    return np.eye(3) + q @ np.diag([gamma, -gamma / 2.0, -gamma / 2.0]) @ q.T


def affine(network: Network, deformation: np.ndarray, *, center=None) -> np.ndarray:
    """Positions ``c + F (X - c)`` of every node (``c`` the origin by default)."""
    f = np.asarray(deformation, dtype=float)
    if f.shape != (3, 3) or not np.linalg.det(f) > 0:
        raise DomainError(f"a deformation gradient is a 3x3 matrix with det > 0, got {deformation!r}")
    c = np.zeros(3) if center is None else np.asarray(center, dtype=float)
    return (network.positions - c) @ f.T + c


def fixed_shell(network: Network, deformation: np.ndarray | None = None) -> Boundary:
    """The sphere's shell fixed at its (affinely deformed) positions; the interior starts affine."""
    if network.shell is None:
        raise DomainError("the network has no shell (build it with fcc_sphere)")
    x = affine(network, np.eye(3) if deformation is None else deformation)
    return Boundary(network.shell.copy(), x)


def pinned_ball(network: Network, radius: float, center=None) -> np.ndarray:
    """Mask of the nodes within ``radius`` of ``center`` (the origin by default)."""
    c = np.zeros(3) if center is None else np.asarray(center, dtype=float)
    if not radius > 0:
        raise DomainError(f"radius must be positive, got {radius!r}")
    return np.linalg.norm(network.positions - c, axis=1) <= radius


def radial_guess(network: Network, cell_radius: float, contraction: float) -> np.ndarray:
    """Positions of the linear-elastic solution ``u(r) = A r + B / r**2`` for a ball of radius
    ``a = cell_radius`` shrunk by ``contraction`` inside a sphere whose shell is fixed.

    Exact for any isotropic linear medium; used as the predictor of the first load step.
    """
    big = network.radius
    a = cell_radius
    x = network.positions
    r = np.linalg.norm(x, axis=1)
    # u(R) = 0, u(a) = -c a  ->  A = -c a^4 / (a^3 - R^3) * (1/a) ... solved below
    # A R + B / R^2 = 0, A a + B / a^2 = -c a
    mat = np.array([[big, 1.0 / big ** 2], [a, 1.0 / a ** 2]])
    coef_a, coef_b = np.linalg.solve(mat, [0.0, -contraction * a])
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(r > a, coef_a * r + coef_b / np.maximum(r, 1e-300) ** 2, -contraction * r)
        scale = np.where(r > 0, (r + u) / np.where(r > 0, r, 1.0), 1.0 - contraction)
    out = x * scale[:, None]
    if network.shell is not None:
        out[network.shell] = x[network.shell]
    return out


def contracted_ball(network: Network, cell_radius: float, contraction: float) -> Boundary:
    """SI §3.2 as a pinned sphere: nodes within ``cell_radius`` of the centre held at
    positions shrunk isotropically by ``contraction`` (0.55 = 55 %), the shell fixed."""
    if not 0.0 <= contraction < 1.0:
        raise DomainError(f"contraction is a fraction in [0, 1), got {contraction!r}")
    if network.shell is None or network.radius is None:
        raise DomainError("the pinned-sphere boundary needs a spherical network (fcc_sphere)")
    if not 0 < cell_radius < network.radius - 1:
        raise DomainError(f"cell_radius must lie in (0, radius - 1), got {cell_radius!r}")
    cell = pinned_ball(network, cell_radius)
    x = radial_guess(network, cell_radius, contraction)
    return Boundary(cell | network.shell, x)


def deform_box(network: Network, deformation: np.ndarray) -> np.ndarray:
    """Box vectors (rows) of a periodic network deformed by ``F``: ``box @ F^T``.

    Together with affinely mapped positions this is the Lees-Edwards deformation of the
    paper (SI §2); pass the result as ``SpringEnergy(network, law, box=...)``.
    """
    if not network.periodic:
        raise DomainError("deform_box needs a periodic network (fcc_box)")
    f = np.asarray(deformation, dtype=float)
    if f.shape != (3, 3) or not np.linalg.det(f) > 0:
        raise DomainError(f"a deformation gradient is a 3x3 matrix with det > 0, got {deformation!r}")
    return network.box @ f.T


def one_pinned_node(network: Network, node: int = 0) -> np.ndarray:
    """Mask fixing one node: removes the three translations of a periodic network."""
    mask = np.zeros(network.n_nodes, dtype=bool)
    mask[node] = True
    return mask
