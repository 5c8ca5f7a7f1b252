"""Linear elastic constants of a periodic spring network at rest, by linear response.

A homogeneous strain ``eps`` of the periodic box stretches bond ``b`` (unit vector ``n_b``, vector
``d_b`` with its periodic image) by ``n_b . eps d_b`` to first order; the nodes then relax
non-affinely by ``u``, adding ``n_b . (u_j - u_i)``. With ``k_b = n_b . K_b n_b`` the axial stiffness
(the whole bond block ``K_b`` at rest, where no spring carries tension) the energy is quadratic,

    E(eps, u) = 1/2 sum_b k_b (n_b . eps d_b + n_b . (u_j - u_i))^2,

and minimising over ``u`` (``H u = -g(eps)``, ``H`` the Hessian, one node pinned against the
translations) gives ``V C_ab = sum_b k_b c_a c_b - g_a . H^-1 g_b`` for the six Voigt strains
(engineering shears), ``c_a`` the affine stretches of strain ``a`` and ``g_a`` its force on the
nodes. The affine part alone is the Born term; the non-affine term is what disorder softens.
A disordered box is cubic only on average: :class:`MeasuredConstants` keeps the full 6 x 6
matrix and its cubic average.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nsim_theory.errors import DomainError

from ..network import SpringEnergy
from ..network.green import CubicConstants
from .exterior import solve_spd

__all__ = ["VOIGT_PAIRS", "MeasuredConstants", "network_elastic_constants"]

#: index pairs (i, j) of the six Voigt components xx, yy, zz, yz, xz, xy
VOIGT_PAIRS = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


@dataclass(frozen=True, repr=False)
class MeasuredConstants:
    """Elastic constants of a periodic network: ``voigt`` the 6 x 6 stiffness (engineering shear
    strains), ``affine`` its Born (affine) part, ``cubic`` the cubic average (C11 the mean of the
    three normal diagonals, C12 of the three normal off-diagonals, C44 of the three shear
    diagonals), ``cubic_residual`` the largest deviation of ``voigt`` from that cubic form
    relative to C11 (0 for a cubic crystal; a disordered box's finite-size anisotropy)."""

    voigt: np.ndarray
    affine: np.ndarray
    cubic: CubicConstants
    cubic_residual: float
    volume: float
    backend: str

    def __repr__(self) -> str:
        c = self.cubic
        return (f"MeasuredConstants(C11={c.c11:.5g}, C12={c.c12:.5g}, C44={c.c44:.5g}, "
                f"cubic_residual={self.cubic_residual:.2g})")


def _cubic_form(c: CubicConstants) -> np.ndarray:
    out = np.zeros((6, 6))
    out[:3, :3] = c.c12
    out[np.arange(3), np.arange(3)] = c.c11
    out[np.arange(3, 6), np.arange(3, 6)] = c.c44
    return out


def network_elastic_constants(energy: SpringEnergy, x: np.ndarray | None = None, *,
                              tension_tol: float = 1e-12) -> MeasuredConstants:
    """The linear elastic constants of a periodic network at its tension-free rest state ``x``
    (default the reference positions) by linear response: one factorisation, six right-hand sides.

    Raises :class:`DomainError` for an open network or a state where a spring carries tension
    (above ``tension_tol`` times the axial stiffness): the quadratic energy above then misses the
    tension's geometric stiffness."""
    net = energy.network
    if not net.periodic or energy.box is None:
        raise DomainError("elastic constants by linear response need a periodic network (fcc_box)")
    x = net.positions if x is None else np.asarray(x, dtype=float)
    d = energy.bond_vectors(x)
    length = np.linalg.norm(d, axis=1)
    n = d / length[:, None]
    blocks = energy.bond_blocks(x)
    k = np.einsum("bi,bij,bj->b", n, blocks, n)
    tension = energy.tension(x)
    if np.any(np.abs(tension) > tension_tol * np.maximum(k, 1.0)):
        raise DomainError(f"the state is not tension-free (largest |f| = {np.abs(tension).max():.3g}): "
                          "linear-response constants here are those of an unstressed network")
    volume = abs(float(np.linalg.det(energy.box)))
    # affine stretch of each bond under each unit Voigt strain: n . eps d
    stretch = np.empty((len(d), 6))
    for a, (i, j) in enumerate(VOIGT_PAIRS):
        # engineering shear gamma: eps_ij = eps_ji = gamma / 2
        stretch[:, a] = n[:, i] * d[:, j] if i == j else 0.5 * (n[:, i] * d[:, j] + n[:, j] * d[:, i])
    born = (stretch * k[:, None]).T @ stretch
    # force of each strain on the nodes: gradient of E in u at u = 0
    forces = np.stack([np.asarray(energy.incidence_t @ ((k * stretch[:, a])[:, None] * n)) for a in range(6)],
                      axis=-1)                                    # (N, 3, 6)
    free = np.ones(net.n_nodes, dtype=bool)
    free[0] = False                                               # pin one node: no translations
    h = energy.hessian(x, free)
    g = forces[free].reshape(-1, 6)
    sol, backend = solve_spd(h, g)
    voigt = (born - g.T @ sol) / volume
    voigt = 0.5 * (voigt + voigt.T)
    off = [voigt[0, 1], voigt[0, 2], voigt[1, 2]]
    cubic = CubicConstants(float(np.mean(np.diag(voigt)[:3])), float(np.mean(off)),
                           float(np.mean(np.diag(voigt)[3:])))
    residual = float(np.abs(voigt - _cubic_form(cubic)).max() / cubic.c11)
    return MeasuredConstants(voigt, born / volume, cubic, residual, volume, backend)
