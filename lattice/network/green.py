"""Point-force response of an unbounded FCC spring network, on the lattice and in the continuum.

The perfect FCC lattice (nearest-neighbour distance 1, cubic cell ``a = sqrt(2)``) of identical
linear central springs of constant ``k`` between nearest neighbours has the dynamical matrix

    D(q) = sum over the 12 neighbour vectors b of k (1 - cos q.b) b b^T     (|b| = 1)

and the lattice Green's function (displacement at lattice vector ``x`` per unit point force at
the origin)

    G(x) = (1 / V_cell) integral over a period cell of the reciprocal lattice of D(q)^-1 cos(q.x) d^3q.

The period cell integrated over here is the primitive cell of the reciprocal (BCC) lattice, the
parallelepiped ``q = B s`` with ``s`` in the unit cube ``[-1/2, 1/2]^3`` and the columns of ``B``
the primitive reciprocal vectors ``(2 pi / a)(-1, 1, 1)`` and its permutations. Its volume
``(2 pi)^3 / v`` (``v = a^3 / 4`` the volume per node) is one Brillouin zone, half the cube of
side ``4 pi / a``; with ``d^3q = V_cell d^3s`` the integral is ``int D(Bs)^-1 cos(Bs.x) d^3s``.
``D`` vanishes only at reciprocal lattice vectors, and the only one in the closed cell is its
centre ``s = 0``, where ``D^-1 ~ 1/q^2``. The cube is cut into six pyramids with apex at ``s = 0``
(one per face); in a pyramid ``s = t p(u, v) / 2`` with ``t`` in [0, 1] and ``p`` a point of its
face, the Jacobian ``t^2 / 8`` cancels the ``1/t^2`` of ``D^-1`` and what is left is analytic in
``(t, u, v)``, so a product Gauss-Legendre rule converges geometrically. ``D(q) = D(-q)`` pairs
opposite pyramids, and cubic symmetry (``G(S x) = S G(x) S^T`` for the 48 signed permutations
``S``) reduces any set of offsets to its canonical representatives. The rule's accuracy for
the default order is measured in docs/notes/green.md.

The long-wave limit ``D(q) -> v C_ijkl q_j q_l`` gives the elastic constants of this lattice,
``C11 = 2 k / a``, ``C12 = C44 = k / a``, and the lattice ``G`` tends at large ``|x|`` to the
continuum Green's function of a cubic medium,

    G(x) = 1 / (8 pi^2 |x|) * closed integral over unit xi perpendicular to x of Gamma(xi)^-1 d phi,

``Gamma_ik(xi) = C_ijkl xi_j xi_l`` the acoustic tensor (Lifshitz-Rozentsveig; for an isotropic
medium it is Kelvin's solution).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from nsim_theory.errors import DomainError

from .geometry import DIRECTIONS, LATTICE_CONSTANT

__all__ = ["NEIGHBOUR_LINES", "RECIPROCAL_PRIMITIVE", "GREEN_ORDER", "CubicConstants", "dynamical_matrix",
           "fcc_cubic_constants", "brillouin_rule", "fcc_green", "fcc_compliance", "cubic_green",
           "lattice_offsets"]

#: the six nearest-neighbour line directions as unit vectors (each stands for +b and -b)
NEIGHBOUR_LINES = DIRECTIONS / math.sqrt(2.0)
#: columns: the primitive vectors of the reciprocal (BCC) lattice, b_i . a_j = 2 pi delta_ij for the
#: FCC primitive vectors a_1 = (0, 1, 1) a/2, a_2 = (1, 0, 1) a/2, a_3 = (1, 1, 0) a/2
RECIPROCAL_PRIMITIVE = (2.0 * math.pi / LATTICE_CONSTANT) * np.array([[-1.0, 1.0, 1.0],
                                                                      [1.0, -1.0, 1.0],
                                                                      [1.0, 1.0, -1.0]])
#: Gauss-Legendre points per pyramid axis of :func:`fcc_green` by default: against order 96, G(0)
#: and every G(x) at |x| <= 20 agree to ~1e-12 absolute (k = 1, G(0) = 0.42; docs/notes/green.md)
GREEN_ORDER = 48


@dataclass(frozen=True)
class CubicConstants:
    """Elastic constants of a medium with cubic symmetry, Voigt notation (stress per strain)."""

    c11: float
    c12: float
    c44: float

    def __post_init__(self) -> None:
        c11, c12, c44 = self.c11, self.c12, self.c44
        # positive definite: C44 > 0, C11 - C12 > 0, C11 + 2 C12 > 0
        if not (math.isfinite(c11) and math.isfinite(c12) and math.isfinite(c44)
                and c44 > 0 and c11 > c12 and c11 + 2.0 * c12 > 0):
            raise DomainError(f"cubic elastic constants must be positive definite (C44 > 0, C11 > C12, "
                              f"C11 + 2 C12 > 0), got C11={c11!r}, C12={c12!r}, C44={c44!r}")

    def acoustic_tensor(self, xi: np.ndarray) -> np.ndarray:
        """``Gamma_ik = C_ijkl xi_j xi_l`` for each row of ``xi`` ``(n, 3)``: ``(n, 3, 3)``.

        Cubic symmetry: ``Gamma_ii = C11 xi_i^2 + C44 (|xi|^2 - xi_i^2)``, ``Gamma_ik = (C12 + C44)
        xi_i xi_k`` for ``i != k``."""
        xi = np.atleast_2d(np.asarray(xi, dtype=float))
        out = (self.c12 + self.c44) * xi[:, :, None] * xi[:, None, :]
        sq = xi * xi
        diag = self.c11 * sq + self.c44 * (sq.sum(axis=1, keepdims=True) - sq)
        idx = np.arange(3)
        out[:, idx, idx] = diag
        return out

    def tensor(self) -> np.ndarray:
        """The full stiffness tensor ``C_ijkl`` ``(3, 3, 3, 3)``."""
        c = np.zeros((3, 3, 3, 3))
        for i in range(3):
            for j in range(3):
                c[i, i, j, j] = self.c11 if i == j else self.c12
                if i != j:
                    c[i, j, i, j] = c[i, j, j, i] = self.c44
        return c


def fcc_cubic_constants(k: float = 1.0) -> CubicConstants:
    """Elastic constants of the perfect FCC lattice of springs ``k`` between nearest neighbours at
    distance 1: ``C11 = 2 k / a``, ``C12 = C44 = k / a`` (``a = sqrt(2)``; a Cauchy solid, C12 = C44).

    From ``C_ijkl = (1 / 2v) sum over the 12 neighbours b of k b_i b_j b_k b_l``: eight neighbours
    have ``b_x^4 = 1/4`` and four have ``b_x^2 b_y^2 = 1/4``, with ``v = a^3 / 4``."""
    _check_k(k)
    return CubicConstants(2.0 * k / LATTICE_CONSTANT, k / LATTICE_CONSTANT, k / LATTICE_CONSTANT)


def _check_k(k: float) -> None:
    if not (isinstance(k, (int, float, np.floating)) and math.isfinite(k) and k > 0):
        raise DomainError(f"the spring constant k must be a positive finite number, got {k!r}")


def dynamical_matrix(q: np.ndarray, k: float = 1.0) -> np.ndarray:
    """``D(q) = sum_b k (1 - cos q.b) b b^T`` over the 12 unit neighbour vectors, for each row of
    ``q`` ``(n, 3)`` (or one 3-vector): ``(n, 3, 3)``. ``1 - cos`` is evaluated as ``2 sin^2(q.b/2)``,
    which keeps its relative accuracy at small ``q``."""
    _check_k(k)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    half = 0.5 * (q @ NEIGHBOUR_LINES.T)                          # (n, 6)
    weight = 4.0 * k * np.sin(half) ** 2                          # +b and -b: 2 * 2 sin^2
    proj = (NEIGHBOUR_LINES[:, :, None] * NEIGHBOUR_LINES[:, None, :]).reshape(6, 9)
    return (weight @ proj).reshape(-1, 3, 3)


def brillouin_rule(order: int = GREEN_ORDER) -> tuple[np.ndarray, np.ndarray]:
    """Points ``q`` ``(n, 3)`` and weights ``(n,)`` of the quadrature of :func:`fcc_green` over the
    primitive reciprocal cell, normalised to the cell (``sum w f(q)`` approximates the cell average of
    ``f``): three pyramids of the six, each weight doubled, so it integrates correctly only even
    ``f(q) = f(-q)``. The points never include ``q = 0``."""
    q, w, _ = _rule(int(order))
    return q.copy(), w.copy()


@lru_cache(maxsize=4)
def _rule(order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points, weights, weights * D(q)^-1 for k = 1 flattened to (n, 9)), read-only."""
    if order < 2:
        raise DomainError(f"the quadrature order must be an integer >= 2, got {order!r}")
    x, wx = np.polynomial.legendre.leggauss(order)
    t, wt = 0.5 * (x + 1.0), 0.5 * wx                              # t in (0, 1)
    tt, uu, vv = (a.ravel() for a in np.meshgrid(t, x, x, indexing="ij"))
    ww = np.einsum("i,j,k->ijk", wt, wx, wx).ravel() * tt ** 2 / 8.0
    points, weights = [], []
    for axis in range(3):                                          # the pyramids of the faces s_axis = +1/2
        s = np.empty((len(tt), 3))
        others = [a for a in range(3) if a != axis]
        s[:, axis] = 0.5 * tt
        s[:, others[0]] = 0.5 * tt * uu
        s[:, others[1]] = 0.5 * tt * vv
        points.append(s @ RECIPROCAL_PRIMITIVE.T)
        weights.append(2.0 * ww)                                   # and the opposite face's pyramid
    q = np.concatenate(points)
    w = np.concatenate(weights)
    inverse = np.linalg.inv(dynamical_matrix(q))
    wd = (w[:, None, None] * inverse).reshape(-1, 9)
    for a in (q, w, wd):
        a.flags.writeable = False
    return q, w, wd


def lattice_offsets(offsets: np.ndarray) -> np.ndarray:
    """Integer FCC coordinates ``p = sqrt(2) x`` (``p.sum()`` even) of lattice vectors ``x`` ``(n, 3)``;
    :class:`DomainError` for a vector that is not one."""
    x = np.atleast_2d(np.asarray(offsets, dtype=float))
    if x.ndim != 2 or x.shape[1] != 3:
        raise DomainError(f"offsets must be 3-vectors (n, 3), got shape {np.shape(offsets)}")
    p = x * math.sqrt(2.0)
    pi = np.rint(p)
    if not np.all(np.abs(p - pi) < 1e-6) or np.any(pi.sum(axis=1) % 2 != 0):
        raise DomainError("every offset must be an FCC lattice vector (nearest-neighbour distance 1)")
    return pi.astype(np.int64)


def fcc_green(offsets: np.ndarray, k: float = 1.0, *, order: int = GREEN_ORDER) -> np.ndarray:
    """The lattice Green's function ``G(x)`` ``(n, 3, 3)`` of the perfect FCC spring lattice (springs
    ``k``) at lattice vectors ``x`` (rows of ``offsets``, nearest-neighbour distance 1): the
    displacement at ``x`` per unit point force at the origin, ``u(x) = G(x) F``.

    Each offset is reduced by cubic symmetry to a canonical one (``|x_1| >= |x_2| >= |x_3| >= 0``),
    the distinct canonical offsets are integrated once with :func:`brillouin_rule` (``order``
    points per axis), and ``G(x) = S^T G(S x) S`` maps them back."""
    _check_k(k)
    p = lattice_offsets(offsets)
    sign = np.where(p < 0, -1, 1)
    perm = np.argsort(-np.abs(p), axis=1, kind="stable")
    canon = np.take_along_axis(np.abs(p), perm, axis=1)
    unique, inverse = np.unique(canon, axis=0, return_inverse=True)
    g_unique = _integrate(unique, order) / k
    # S[i, perm[i]] = sign[perm[i]] maps p to canon = S p, and G(p) = S^T G(canon) S
    n = len(p)
    s = np.zeros((n, 3, 3))
    rows = np.arange(n)[:, None]
    s[rows, np.arange(3)[None, :], perm] = np.take_along_axis(sign, perm, axis=1)
    g = g_unique[inverse.ravel()]
    return np.einsum("nji,njk,nkl->nil", s, g, s)


def _integrate(p: np.ndarray, order: int, chunk_entries: int = 4_000_000) -> np.ndarray:
    """``sum_points w D^-1 cos(q.x)`` for integer offsets ``p`` ``(n, 3)``, k = 1: ``(n, 3, 3)``."""
    q, _, wd = _rule(int(order))
    x = p / math.sqrt(2.0)
    out = np.empty((len(p), 9))
    step = max(1, chunk_entries // len(q))
    for lo in range(0, len(p), step):
        out[lo:lo + step] = np.cos(x[lo:lo + step] @ q.T) @ wd
    out = out.reshape(-1, 3, 3)
    return 0.5 * (out + out.transpose(0, 2, 1))


def fcc_compliance(k: float = 1.0, *, order: int = GREEN_ORDER) -> float:
    """``g`` with ``G(0) = g I``: the displacement per unit force of a node of the unbounded perfect
    lattice (springs ``k``), any direction. Cubic symmetry makes ``G(0)`` isotropic; this is checked
    on the computed matrix (to 1e-10 relative) before ``g`` is returned."""
    g0 = fcc_green(np.zeros((1, 3)), k, order=order)[0]
    g = float(np.trace(g0)) / 3.0
    if not np.allclose(g0, g * np.eye(3), rtol=0.0, atol=1e-10 * abs(g)):
        raise ArithmeticError(f"G(0) is not a multiple of the identity to 1e-10 at order {order} "
                              f"(the quadrature is too coarse; order >= 24 resolves it): {g0!r}")
    return g


def cubic_green(offsets: np.ndarray, constants: CubicConstants, *, points: int = 64) -> np.ndarray:
    """Continuum Green's function ``G(x)`` ``(n, 3, 3)`` of an unbounded cubic medium at nonzero
    ``x`` (rows of ``offsets``): ``1 / (8 pi^2 |x|)`` times the closed integral over the unit circle
    ``xi(phi)`` perpendicular to ``x`` of the inverse acoustic tensor, by the trapezoidal rule on
    ``points`` angles (periodic and analytic: geometric convergence; for the perfect lattice's
    constants, and for C11 = 10, C12 = 1, C44 = 20, 32 angles already reach 1e-14 of 512).

    Cubic axes are the coordinate axes, as for the lattice built by :mod:`lattice.network.geometry`.
    """
    x = np.atleast_2d(np.asarray(offsets, dtype=float))
    if x.ndim != 2 or x.shape[1] != 3:
        raise DomainError(f"offsets must be 3-vectors (n, 3), got shape {np.shape(offsets)}")
    r = np.linalg.norm(x, axis=1)
    if not np.all(r > 0) or not np.all(np.isfinite(r)):
        raise DomainError("the continuum Green's function is singular at x = 0 (and needs finite offsets)")
    if int(points) != points or points < 4:
        raise DomainError(f"points must be an integer >= 4, got {points!r}")
    n_hat = x / r[:, None]
    helper = np.eye(3)[np.argmin(np.abs(n_hat), axis=1)]
    m1 = np.cross(n_hat, helper)
    m1 /= np.linalg.norm(m1, axis=1, keepdims=True)
    m2 = np.cross(n_hat, m1)
    # Gamma(xi) = Gamma(-xi): the half circle phi in [0, pi) with its weight doubled
    phi = np.pi * np.arange(int(points)) / int(points)
    out = np.zeros((len(x), 3, 3))
    for c, s in zip(np.cos(phi), np.sin(phi), strict=True):
        out += np.linalg.inv(constants.acoustic_tensor(c * m1 + s * m2))
    out *= (2.0 * np.pi / int(points)) / (8.0 * np.pi ** 2 * r[:, None, None])
    return out
