"""A rigid, affinely contracted cell with force and torque balance (SI §2, Fig. 3).

The cell is the set of nodes initially inside an ellipsoid (centre ``X_c``, semi-axes,
orientation ``Q`` whose columns are the body axes). It carries a prescribed affine
deformation ``A`` in the body frame (e.g. ``diag(0.5, 1, 1)``: 50 % contraction along the
long axis), and otherwise moves as one rigid body with six degrees of freedom::

    x_i = c + R(theta) r_i,        r_i = Q A Q^T (X_i - X_c),

``c`` its translation and ``theta`` a rotation vector (``R = exp([theta]_x)``). Minimising
the network energy over the free nodes *and* ``(c, theta)`` makes the net force and the net
torque of the network on the body vanish at equilibrium: ``dE/dc = -F_net`` and
``dE/dtheta = -J(theta)^T tau_net`` with ``J`` the (invertible, ``|theta| < 2 pi``) Jacobian of
the rotation map.

Method (why this route)
-----------------------
:class:`BodyEnergy` is a *reduced-coordinate energy* that the unchanged Newton-Krylov
:func:`lattice.solve.minimize` minimises. Its state is an ``(N + 2, 3)`` array: rows
``0..N-1`` are node positions, except that the body rows hold the body-frame offsets
``r_i`` (held "fixed", so :func:`lattice.solve.continuation` can ramp the contraction
``A(s) = I + s (A - I)`` like any prescribed boundary); row ``N`` is ``c`` and row ``N+1``
is ``ell * theta`` (``ell`` = largest ``|X_i - X_c|`` of the body, so that this row is in
units of length, its gradient in units of force, and the solver's step cap and residual
apply to it like to a node). The reduced gradient and the sparse Hessian follow from the
chain rule:

    H_red = J^T H J + sum_i g_i . d2 x_i / dtheta dtheta

where ``J`` stacks ``dx_i/dc = I`` and ``dx_i/dtheta_a = (dR/dtheta_a) r_i``. The derivatives
of ``R`` (first and second, any ``theta``) are exact, from the block-triangular matrix
exponential (Van Loan), so the Hessian is the true one and Newton converges quadratically.
Springs with both ends in the body keep their length under any rigid motion: they are
dropped (the body is rigid; they would contribute exactly zero and might leave a law's
domain when the body is contracted). The PSD variant the solver uses far from the solution
is ``J^T H_psd J`` plus the positive part of the geometric rotation term: PSD by
construction. The body contributes two extra 3x3 block rows (coupled to the free nodes next
to the body) to the BSR matrix, which the AMG preconditioner and CG take as they are.

This module relies on the duck-typed energy protocol :func:`minimize` and
:func:`lattice.measure.linear_stiffness` use: ``n_nodes``, ``evaluate``, ``pattern(free)``
(``n_free``, ``free_index``, ``fill``), ``bond_blocks`` and ``network.positions``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sps

from nsim_theory.errors import DomainError

from .boundaries import axis_frame
from .energy import Evaluation, SpringEnergy, cached_by_mask
from .geometry import Network

__all__ = ["RigidBody", "ellipsoid_body", "BodyEnergy", "body_guess",
           "rotation_derivatives", "skew"]


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix ``[v]_x`` (``[v]_x w = v x w``)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


_E = np.array([skew(e) for e in np.eye(3)])


def rotation_derivatives(theta: np.ndarray, second: bool = False):
    """``R = exp([theta]_x)``, ``dR[a] = dR/dtheta_a`` and (``second``) ``d2R[a, b]``.

    Exact at any ``theta``: derivatives of the matrix exponential are the off-diagonal blocks
    of the exponential of a block upper-triangular matrix (Van Loan 1978).
    """
    th = np.asarray(theta, dtype=float)
    x = skew(th)
    r = sla.expm(x)
    dr = np.empty((3, 3, 3))
    if not second:
        m = np.zeros((6, 6))
        m[:3, :3] = m[3:, 3:] = x
        for a in range(3):
            m[:3, 3:] = _E[a]
            dr[a] = sla.expm(m)[:3, 3:]
        return r, dr
    d2 = np.empty((3, 3, 3, 3))
    half = np.empty((3, 3, 3, 3))     # half[a, b]: the (1,3) block with E_a then E_b
    m = np.zeros((9, 9))
    m[:3, :3] = m[3:6, 3:6] = m[6:, 6:] = x
    for a in range(3):
        for b in range(3):
            m[:3, 3:6] = _E[a]
            m[3:6, 6:] = _E[b]
            big = sla.expm(m)
            half[a, b] = big[:3, 6:]
            if a == b:
                dr[a] = big[:3, 3:6]
    for a in range(3):
        for b in range(3):
            d2[a, b] = half[a, b] + half[b, a]
    return r, dr, d2


# ----------------------------------------------------------------------------- the body
@dataclass(frozen=True, eq=False)
class RigidBody:
    """A rigid set of nodes with a prescribed body-frame affine deformation.

    Attributes
    ----------
    nodes : (n_b,) int
        The body's node indices (sorted).
    center : (3,)
        Reference centre ``X_c`` (the rigid translation starts there).
    frame : (3, 3)
        Rotation whose columns are the body axes (the first is the long axis).
    deformation : (3, 3)
        ``A`` in the body frame (``diag(1 - C, 1, 1)`` for a contraction ``C`` along the long axis).
    semi_axes : (3,) or None
        The ellipsoid's semi-axes along the body axes, if it was built from one.
    scale : float
        ``ell``: largest ``|X_i - X_c|`` of the body, the length unit of the rotation row.
    """

    nodes: np.ndarray
    center: np.ndarray
    frame: np.ndarray
    deformation: np.ndarray
    semi_axes: np.ndarray | None
    scale: float
    n_nodes: int                      # nodes of the whole network

    def __post_init__(self) -> None:
        for name in ("nodes", "center", "frame", "deformation", "semi_axes"):
            arr = getattr(self, name)
            if arr is not None:
                arr.flags.writeable = False

    @property
    def mask(self) -> np.ndarray:
        m = np.zeros(self.n_nodes, dtype=bool)
        m[self.nodes] = True
        return m

    @property
    def axis(self) -> np.ndarray:
        """The long (first) body axis in the lab frame."""
        return self.frame[:, 0].copy()

    def world_deformation(self, load: float = 1.0) -> np.ndarray:
        """``Q A(s) Q^T`` with ``A(s) = I + s (A - I)``."""
        a = np.eye(3) + load * (self.deformation - np.eye(3))
        return self.frame @ a @ self.frame.T

    def offsets(self, reference: np.ndarray, load: float = 1.0) -> np.ndarray:
        """Body-frame offsets ``r_i = Q A(s) Q^T (X_i - X_c)`` of the body nodes."""
        return (reference[self.nodes] - self.center) @ self.world_deformation(load).T

    def with_deformation(self, deformation: np.ndarray) -> "RigidBody":
        """The same nodes and frame with another body-frame deformation."""
        return replace(self, deformation=_check_deformation(deformation))


def _check_deformation(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    if a.shape != (3, 3) or not np.all(np.isfinite(a)) or not np.linalg.det(a) > 0:
        raise DomainError(f"the body deformation must be a finite 3x3 matrix with det > 0, got {a!r}")
    return a


def ellipsoid_body(network: Network, semi_axes, *, center=None, axis=(1.0, 1.0, 1.0), frame=None,
                   contraction: float = 0.5, deformation=None) -> RigidBody:
    """The nodes initially inside an ellipsoid, as a :class:`RigidBody`.

    Parameters
    ----------
    semi_axes
        Three semi-axes along the body axes (the paper's Fig. 3 cell: ``(7.1, 1.4, 1.4)``,
        long axis 14.2).
    center
        Ellipsoid centre (default the origin, the sphere's central node).
    axis, frame
        The long axis direction (default (111)), or a full rotation ``frame`` (columns = body axes).
    contraction
        Fractional contraction along the first body axis (``A = diag(1 - C, 1, 1)``), unless
        ``deformation`` gives ``A`` (body frame) directly.

    Raises
    ------
    DomainError
        For an empty or degenerate body, an ellipsoid reaching the shell (or beyond the
        system), a periodic network or bad parameters.
    """
    if network.periodic:
        raise DomainError("a rigid body needs an open (spherical) network; periodic boxes are not supported")
    ax = np.array(semi_axes, dtype=float)
    if ax.shape != (3,) or not np.all(np.isfinite(ax)) or not np.all(ax > 0):
        raise DomainError(f"semi_axes must be three positive numbers, got {semi_axes!r}")
    c = np.zeros(3) if center is None else np.array(center, dtype=float)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise DomainError(f"center must be a finite 3-vector, got {center!r}")
    if frame is None:
        q = axis_frame(axis)
    else:
        q = np.array(frame, dtype=float)
        if q.shape != (3, 3) or not np.allclose(q.T @ q, np.eye(3), atol=1e-10) or np.linalg.det(q) < 0:
            raise DomainError("frame must be a rotation matrix (orthonormal columns, det +1)")
    if deformation is None:
        if not (isinstance(contraction, (int, float)) and 0.0 <= contraction < 1.0):
            raise DomainError(f"contraction is a fraction in [0, 1), got {contraction!r}")
        a = np.diag([1.0 - contraction, 1.0, 1.0])
    else:
        a = _check_deformation(deformation)
    if network.radius is not None:
        reach = float(np.linalg.norm(c) + ax.max())
        if reach >= network.radius - 1.0:
            raise DomainError(f"the ellipsoid reaches {reach:.3g} from the system centre, beyond the free "
                              f"interior (radius {network.radius:g} minus the shell): shrink it or move it")
    local = (network.positions - c) @ q / ax
    inside = np.einsum("ij,ij->i", local, local) <= 1.0 + 1e-12
    nodes = np.nonzero(inside)[0]
    if len(nodes) == 0:
        raise DomainError("the ellipsoid holds no lattice node: the body would be empty")
    if network.shell is not None and np.any(network.shell[nodes]):
        raise DomainError("the ellipsoid holds shell nodes: it reaches the fixed boundary")
    rel = network.positions[nodes] - c
    inertia = np.einsum("ij,ij->", rel, rel) * np.eye(3) - rel.T @ rel
    if len(nodes) < 3 or np.linalg.eigvalsh(inertia)[0] <= 1e-9:
        raise DomainError(f"the body's {len(nodes)} node(s) are collinear: its rotations are not determined "
                          "(enlarge the ellipsoid)")
    scale = float(np.sqrt(np.max(np.einsum("ij,ij->i", rel, rel))))
    return RigidBody(nodes, c, q, a, ax, scale, network.n_nodes)


# ----------------------------------------------------------------------------- reduced energy
@dataclass(frozen=True)
class _ReducedNetwork:
    positions: np.ndarray            # (N + 2, 3): reference nodes, then the centre, then 0


@dataclass(frozen=True)
class _Blocks:
    """What :meth:`BodyEnergy.bond_blocks` hands to :meth:`_BodyPattern.fill`."""

    blocks: np.ndarray               # (m', 3, 3) per kept bond
    jac: np.ndarray                  # (n_b, 3, 3): column a = dR/dtheta_a r_i / ell
    geometric: np.ndarray            # (3, 3) sum_i g_i . d2x_i/dphi dphi


class BodyEnergy:
    """Network energy in reduced coordinates: free nodes plus a rigid body's ``(c, ell theta)``.

    Parameters
    ----------
    energy
        The network's :class:`SpringEnergy` (open network).
    body
        The :class:`RigidBody`; springs with both ends in it are dropped (rigid).

    Notes
    -----
    The state ``y`` is ``(N + 2, 3)`` (see the module docstring); build it with :meth:`state`,
    map it to node positions with :meth:`positions`. ``external`` forces in :meth:`evaluate`
    act on the rows of ``y`` (row ``N``: a force on the body; row ``N+1``: a torque / ``ell``
    at ``theta = 0``).
    """

    def __init__(self, energy: SpringEnergy, body: RigidBody) -> None:
        net = energy.network
        if net.periodic:
            raise DomainError("BodyEnergy supports open networks only")
        if body.n_nodes != net.n_nodes:
            raise DomainError(f"the body was built for {body.n_nodes} nodes, the network has {net.n_nodes}")
        self.full = energy
        self.body = body
        self.ell = float(body.scale)
        n = net.n_nodes
        mask = body.mask
        b = net.bonds
        internal = mask[b[:, 0]] & mask[b[:, 1]]
        self.dropped_bonds = int(internal.sum())
        self.kept = np.nonzero(~internal)[0]
        sub = replace(net, bonds=np.ascontiguousarray(b[self.kept]))
        #: the energy of the springs that are not inside the body
        self.inner = SpringEnergy(sub, energy.law)
        self.law = energy.law
        self._n = n
        self._mask = mask
        self._local = np.full(n, -1, dtype=np.int64)
        self._local[body.nodes] = np.arange(len(body.nodes))
        ref = np.vstack([net.positions, body.center[None], np.zeros((1, 3))])
        ref.flags.writeable = False
        self.network = _ReducedNetwork(ref)
        self._patterns: dict[bytes, _BodyPattern] = {}
        self._cache: tuple[np.ndarray, Evaluation, np.ndarray] | None = None

    # ------------------------------------------------------------------ state
    @property
    def n_nodes(self) -> int:
        """Rows of the reduced state: the network's nodes plus two body rows."""
        return self._n + 2

    def state(self, x: np.ndarray | None = None, *, load: float = 1.0, translation=None,
              rotation=None) -> np.ndarray:
        """A reduced state from node positions ``x`` (default the reference), the contraction
        at ``load``, the body translated by ``translation`` and rotated by ``rotation`` (a
        rotation vector); the body rows of ``x`` are ignored."""
        net = self.full.network
        y = np.empty((self._n + 2, 3))
        y[:self._n] = net.positions if x is None else np.asarray(x, dtype=float)
        y[self.body.nodes] = self.body.offsets(net.positions, load)
        y[self._n] = self.body.center + (0.0 if translation is None else np.asarray(translation, float))
        y[self._n + 1] = self.ell * (np.zeros(3) if rotation is None else np.asarray(rotation, float))
        return y

    def fixed(self, fixed: np.ndarray | None = None) -> np.ndarray:
        """The reduced fixed mask: the network's ``fixed`` plus the body rows (not the 6 dofs)."""
        f = np.zeros(self._n, dtype=bool) if fixed is None else np.asarray(fixed, dtype=bool)
        if f.shape != (self._n,):
            raise DomainError(f"fixed must be a boolean mask of length {self._n}, got shape {f.shape}")
        if np.any(f[self.body.nodes]):
            raise DomainError("body nodes cannot be fixed: they move with the body's rigid degrees of freedom")
        return np.concatenate([f | self._mask, [False, False]])

    def rigid(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(c, theta, R)`` of a state."""
        c = np.array(y[self._n], dtype=float)
        theta = np.array(y[self._n + 1], dtype=float) / self.ell
        return c, theta, sla.expm(skew(theta))

    def positions(self, y: np.ndarray) -> np.ndarray:
        """The ``(N, 3)`` node positions of a state (body nodes at ``c + R r_i``)."""
        y = np.asarray(y)
        if y.shape != (self._n + 2, 3):
            raise DomainError(f"a reduced state has shape ({self._n + 2}, 3), got {y.shape}")
        c, _, r = self.rigid(y)
        x = np.array(y[:self._n], dtype=float)
        x[self.body.nodes] = c + y[self.body.nodes] @ r.T
        return x

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, y: np.ndarray, external: np.ndarray | None = None) -> Evaluation:
        """Energy, reduced gradient and tensions (of the kept springs) at state ``y``."""
        x = self.positions(y)
        ev = self.inner.evaluate(x)
        if not np.isfinite(ev.energy):
            return Evaluation(np.inf, np.full(y.shape, np.nan), ev.tension, np.inf)
        grad = np.zeros((self._n + 2, 3))
        grad[:self._n] = ev.gradient
        gb = ev.gradient[self.body.nodes]
        grad[self.body.nodes] = 0.0
        grad[self._n] = gb.sum(axis=0)
        _, dr = rotation_derivatives(np.asarray(y[self._n + 1], float) / self.ell)
        m = gb.T @ np.asarray(y[self.body.nodes], float)        # sum_i g_i r_i^T
        grad[self._n + 1] = np.einsum("akl,kl->a", dr, m) / self.ell
        energy, scale = ev.energy, ev.energy_scale
        if external is not None:
            work = float(np.einsum("ij,ij->", external, y))
            energy -= work
            scale += abs(work)
            grad -= external
        self._cache = (np.array(y, dtype=float), ev, x)
        return Evaluation(energy, grad, ev.tension, scale)

    def energy(self, y: np.ndarray) -> float:
        return self.evaluate(y).energy

    def gradient(self, y: np.ndarray) -> np.ndarray:
        return self.evaluate(y).gradient

    def in_domain(self, y: np.ndarray) -> bool:
        return self.inner.in_domain(self.positions(y))

    def _node_eval(self, y: np.ndarray) -> tuple[Evaluation, np.ndarray]:
        if self._cache is not None and np.array_equal(self._cache[0], y):
            return self._cache[1], self._cache[2]
        x = self.positions(y)
        return self.inner.evaluate(x), x

    def body_forces(self, y: np.ndarray) -> dict:
        """Forces of the network on the body at state ``y``.

        ``net_force = sum_i t_i`` and ``net_torque = sum_i (x_i - c) x t_i`` (``t_i = -dE/dx_i``,
        springs to the body's outside only), with the scales they vanish relative to:
        ``total_force = sum_i |t_i|`` and ``total_torque = sum_i |x_i - c| |t_i|``.
        """
        ev, x = self._node_eval(np.asarray(y, float))
        t = -ev.gradient[self.body.nodes]
        c = np.asarray(y[self._n], float)
        arm = x[self.body.nodes] - c
        f_net = t.sum(axis=0)
        tau = np.cross(arm, t).sum(axis=0)
        tn = np.linalg.norm(t, axis=1)
        total_f = float(tn.sum())
        total_t = float((np.linalg.norm(arm, axis=1) * tn).sum())
        return {"net_force": f_net, "net_torque": tau, "total_force": total_f, "total_torque": total_t,
                "relative_force": float(np.linalg.norm(f_net) / total_f) if total_f > 0 else 0.0,
                "relative_torque": float(np.linalg.norm(tau) / total_t) if total_t > 0 else 0.0}

    # ------------------------------------------------------------------ Hessian
    def bond_blocks(self, y: np.ndarray, *, psd: bool = False) -> _Blocks:
        """Per-spring stiffness blocks and the body's chain-rule pieces at state ``y``."""
        y = np.asarray(y, dtype=float)
        ev, x = self._node_eval(y)
        blocks = self.inner.bond_blocks(x, psd=psd)
        theta = y[self._n + 1] / self.ell
        _, dr, d2r = rotation_derivatives(theta, second=True)
        r = y[self.body.nodes]
        jac = np.einsum("akl,il->ika", dr, r) / self.ell               # (n_b, 3 [x], 3 [a])
        gb = ev.gradient[self.body.nodes]
        m = gb.T @ r
        geo = np.einsum("abkl,kl->ab", d2r, m) / self.ell ** 2
        geo = 0.5 * (geo + geo.T)
        if psd:
            w, v = np.linalg.eigh(geo)
            geo = (v * np.maximum(w, 0.0)) @ v.T
        return _Blocks(blocks, jac, geo)

    def pattern(self, free: np.ndarray) -> "_BodyPattern":
        """The (cached) reduced Hessian pattern for a reduced free mask (see :meth:`fixed`)."""
        return cached_by_mask(self._patterns, free, lambda m: _BodyPattern(self, m))

    def hessian(self, y: np.ndarray, free: np.ndarray | None = None, *, psd: bool = False) -> sps.bsr_matrix:
        """Reduced Hessian over the free rows (default: every non-body node plus the 6 dofs)."""
        free = ~self.fixed() if free is None else free
        return self.pattern(free).fill(self.bond_blocks(y, psd=psd))


class _BodyPattern:
    """BSR (3x3) structure of the reduced Hessian: free nodes, then the ``c`` and ``ell theta`` rows."""

    def __init__(self, owner: BodyEnergy, free: np.ndarray) -> None:
        n = owner._n
        if free.shape != (n + 2,):
            raise DomainError(f"the reduced free mask has length {n + 2}, got shape {free.shape}")
        if np.any(free[owner.body.nodes]) or not (free[n] and free[n + 1]):
            raise DomainError("in the reduced problem body rows are fixed and the two rigid rows free "
                              "(use BodyEnergy.fixed)")
        self.free = free.copy()
        nodes_free = free[:n]
        nf = int(nodes_free.sum())
        self.n_free = nf + 2
        self.free_index = np.full(n + 2, -1, dtype=np.int64)
        self.free_index[np.nonzero(free)[0]] = np.arange(nf + 2)
        ic, ip = nf, nf + 1                                  # block rows of c and ell theta
        bonds = owner.inner.network.bonds
        fi = self.free_index[bonds[:, 0]]
        fj = self.free_index[bonds[:, 1]]
        body = owner._mask
        bi_body, bj_body = body[bonds[:, 0]], body[bonds[:, 1]]
        both = (fi >= 0) & (fj >= 0)
        self.coupled = np.nonzero(both)[0]
        # bonds from the body to a free node (interface) and from the body to anything outside it
        iface = (bi_body & (fj >= 0)) | (bj_body & (fi >= 0))
        self.iface = np.nonzero(iface)[0]
        self.iface_body = owner._local[np.where(bi_body, bonds[:, 0], bonds[:, 1])[self.iface]]
        self.iface_free = np.where(bi_body, fj, fi)[self.iface]
        touch = bi_body | bj_body
        self.touch = np.nonzero(touch)[0]
        self.touch_body = owner._local[np.where(bi_body, bonds[:, 0], bonds[:, 1])[self.touch]]
        near, inv = np.unique(self.iface_free, return_inverse=True)
        nn = len(near)
        #: (interface free nodes x interface bonds) summation
        self.gather = sps.csr_matrix((np.ones(len(self.iface)), (inv, np.arange(len(self.iface)))),
                                     shape=(nn, len(self.iface)))
        diag = np.arange(nf + 2)
        rows = np.concatenate([diag, fi[both], fj[both], near, near, np.full(nn, ic), np.full(nn, ip), [ic, ip]])
        cols = np.concatenate([diag, fj[both], fi[both], np.full(nn, ic), np.full(nn, ip), near, near, [ip, ic]])
        order = np.lexsort((cols, rows))
        slot = np.empty(len(order), dtype=np.int64)
        slot[order] = np.arange(len(order))
        k = 0

        def take(count: int) -> np.ndarray:
            nonlocal k
            out = slot[k:k + count]
            k += count
            return out

        nb = len(self.coupled)
        self.slot_diag = take(nf + 2)
        self.slot_ij, self.slot_ji = take(nb), take(nb)
        self.slot_jc, self.slot_jp, self.slot_cj, self.slot_pj = take(nn), take(nn), take(nn), take(nn)
        self.slot_cp, self.slot_pc = take(1)[0], take(1)[0]
        self.indices = cols[order].astype(np.int32)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=nf + 2))]).astype(np.int32)
        self.nnzb = len(order)
        ends = np.concatenate([fi, fj])
        bidx = np.concatenate([np.arange(len(bonds)), np.arange(len(bonds))])
        ok = (ends >= 0) & (ends < nf)
        self.incidence = sps.csr_matrix((np.ones(ok.sum()), (ends[ok], bidx[ok])), shape=(nf, len(bonds)))
        self._nf = nf

    def fill(self, parts: _Blocks) -> sps.bsr_matrix:
        """The reduced BSR Hessian from :meth:`BodyEnergy.bond_blocks`."""
        blocks, jac = parts.blocks, parts.jac
        nf = self._nf
        data = np.zeros((self.nnzb, 3, 3))
        data[self.slot_diag[:nf]] = (self.incidence @ blocks.reshape(-1, 9)).reshape(-1, 3, 3)
        off = -blocks[self.coupled]
        data[self.slot_ij] = off
        data[self.slot_ji] = off
        # free node j -- body: d2E/dx_j dc = -K, d2E/dx_j dphi = -K J_i
        k_if = blocks[self.iface]
        kj_if = np.einsum("bkl,bla->bka", k_if, jac[self.iface_body])
        jc = -(self.gather @ k_if.reshape(-1, 9)).reshape(-1, 3, 3)
        jp = -(self.gather @ kj_if.reshape(-1, 9)).reshape(-1, 3, 3)
        data[self.slot_jc] = jc
        data[self.slot_jp] = jp
        data[self.slot_cj] = np.transpose(jc, (0, 2, 1))
        data[self.slot_pj] = np.transpose(jp, (0, 2, 1))
        # body -- body: sum over springs leaving the body of J_i^T K J_i, plus the geometric term
        k_t = blocks[self.touch]
        j_t = jac[self.touch_body]
        kj_t = np.einsum("bkl,bla->bka", k_t, j_t)
        cc = k_t.sum(axis=0)
        cp = kj_t.sum(axis=0)
        pp = np.einsum("bka,bkc->ac", j_t, kj_t) + parts.geometric
        data[self.slot_diag[nf]] = cc
        data[self.slot_diag[nf + 1]] = 0.5 * (pp + pp.T)
        data[self.slot_cp] = cp
        data[self.slot_pc] = cp.T
        n = 3 * self.n_free
        return sps.bsr_matrix((data, self.indices, self.indptr), shape=(n, n), blocksize=(3, 3))


def body_guess(body_energy: BodyEnergy, load: float, x: np.ndarray | None = None,
               translation=None) -> np.ndarray:
    """A smooth first guess at contraction ``load``: nodes outside the body displaced by the
    body's affine field ``(Q A(s) Q^T - I)(X - X_c)`` times ``rho^-3`` (``rho`` the ellipsoidal
    radius, 1 on the surface; a far field decaying as ``1/r^2``), faded to zero at the shell."""
    b = body_energy.body
    net = body_energy.full.network
    ref = net.positions if x is None else np.asarray(x, float)
    y = body_energy.state(ref, load=load, translation=translation)
    if b.semi_axes is None:
        return y
    rel = net.positions - b.center
    loc = rel @ b.frame / b.semi_axes
    rho = np.sqrt(np.einsum("ij,ij->i", loc, loc))
    w = np.clip(1.0 / np.maximum(rho, 1.0) ** 3, 0.0, 1.0)
    if net.radius is not None:
        dist = np.linalg.norm(net.positions, axis=1)
        w *= np.clip((net.radius - 1.0 - dist) / max(0.25 * net.radius, 1.0), 0.0, 1.0)
    u = rel @ (b.world_deformation(load) - np.eye(3)).T
    outside = ~body_energy._mask
    y[:body_energy._n][outside] = ref[outside] + (w[:, None] * u)[outside]
    if net.shell is not None:
        y[:body_energy._n][net.shell] = ref[net.shell]
    return y
