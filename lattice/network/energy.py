"""Energy, forces and the sparse Hessian of a spring network, vectorised over bonds.

A spring of rest length 1 and length ``l`` has extension ``x = l - 1``, tension
``f(x)`` and energy ``E(x) = integral_0^x f``. With ``n`` the unit bond vector the
3x3 stiffness block of one bond is

    K = f'(x) n n^T + (f(x) / l) (I - n n^T)

(axial stiffness plus the geometric, transverse stiffness of the tension). The
Hessian holds ``+K`` on the two diagonal blocks and ``-K`` on the two off-diagonal ones.
Its *PSD variant* drops the transverse term of compressed springs (``f < 0``), which is
the only negative part when ``f' > 0``.

The sparsity pattern (3x3 blocks over the free nodes) is built once per network and
free mask, then refilled at every call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sps

from nsim_theory import Law, as_law
from nsim_theory.errors import DomainError, LawError

from .geometry import Network

__all__ = ["SpringEnergy", "Evaluation", "HessianPattern", "cached_by_mask"]


@dataclass(frozen=True)
class Evaluation:
    """Energy and forces at one configuration."""

    energy: float
    gradient: np.ndarray        # (N, 3) dE/dx (external force included)
    tension: np.ndarray         # (m,) f(l - 1) per bond
    energy_scale: float         # magnitude of the summed terms: sets the float64 noise floor of ``energy``

    @property
    def max_bond_force(self) -> float:
        return float(np.max(np.abs(self.tension))) if self.tension.size else 0.0


class HessianPattern:
    """Block-sparse (BSR, 3x3) structure of the Hessian restricted to the free nodes.

    Built once; :meth:`fill` turns per-bond blocks into the matrix without reallocating
    the structure.
    """

    def __init__(self, bonds: np.ndarray, free: np.ndarray) -> None:
        n = free.shape[0]
        self.free = free.copy()
        self.free_index = np.full(n, -1, dtype=np.int64)
        self.free_index[free] = np.arange(int(free.sum()))
        nf = int(free.sum())
        self.n_free = nf
        fi = self.free_index[bonds[:, 0]]
        fj = self.free_index[bonds[:, 1]]
        both = (fi >= 0) & (fj >= 0)
        self.coupled = np.nonzero(both)[0]                 # bonds giving off-diagonal blocks
        rows = np.concatenate([np.arange(nf), fi[both], fj[both]])
        cols = np.concatenate([np.arange(nf), fj[both], fi[both]])
        order = np.lexsort((cols, rows))
        slot = np.empty(len(order), dtype=np.int64)
        slot[order] = np.arange(len(order))
        self.slot_diag = slot[:nf]
        nb = len(self.coupled)
        self.slot_ij = slot[nf:nf + nb]
        self.slot_ji = slot[nf + nb:]
        self.indices = cols[order].astype(np.int32)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=nf))]).astype(np.int32)
        self.nnzb = len(order)
        # one gather builds the BSR data: slot -> row of [diagonal blocks; -bond blocks]
        src = np.empty(self.nnzb, dtype=np.int64)
        src[self.slot_diag] = np.arange(nf)
        src[self.slot_ij] = nf + self.coupled
        src[self.slot_ji] = nf + self.coupled
        self._source = src
        # free-node incidence (|B|): diagonal blocks are sums of the blocks of incident bonds
        ends = np.concatenate([fi, fj])
        bidx = np.concatenate([np.arange(len(bonds)), np.arange(len(bonds))])
        ok = ends >= 0
        self.incidence = sps.csr_matrix((np.ones(ok.sum()), (ends[ok], bidx[ok])), shape=(nf, len(bonds)))

    def fill(self, blocks: np.ndarray) -> sps.bsr_matrix:
        """The BSR Hessian from per-bond stiffness blocks ``(m, 3, 3)``."""
        flat = blocks.reshape(-1, 9)
        stacked = np.empty((self.n_free + len(flat), 9))
        stacked[:self.n_free] = self.incidence @ flat
        np.negative(flat, out=stacked[self.n_free:])
        data = np.take(stacked, self._source, axis=0).reshape(-1, 3, 3)
        n = 3 * self.n_free
        return sps.bsr_matrix((data, self.indices, self.indptr), shape=(n, n), blocksize=(3, 3))


class SpringEnergy:
    """The elastic energy of a :class:`~lattice.network.Network` whose springs follow ``law``.

    Parameters
    ----------
    network
        The springs and their rest geometry (rest length 1).
    law
        A :class:`nsim_theory.Law`, catalog name or expression; it must be stable
        (``f' > 0`` everywhere), else :class:`~nsim_theory.errors.LawError`.
    box
        Current periodic box vectors (rows) for a periodic network; default the
        network's own box. Deform a box with :func:`lattice.network.deform_box`.
    """

    def __init__(self, network: Network, law: Law | str = "exponential", *, box: np.ndarray | None = None,
                 **law_params: float) -> None:
        self.law: Law = as_law(law, **law_params)
        if not self.law.validation.stable:
            raise LawError(f"{self.law!r} cannot be a network spring: "
                           f"{self.law.validation.compression_note}")
        self.network = network
        self._f = self.law.np.f
        self._df = self.law.np.df
        self._e = self.law.np.energy
        self.lo, self.hi = self.law.domain
        self._k0 = self.law.k0
        b = network.bonds
        m, n = network.n_bonds, network.n_nodes
        self._i = b[:, 0].copy()
        self._j = b[:, 1].copy()
        rows = np.concatenate([np.arange(m), np.arange(m)])
        cols = np.concatenate([self._j, self._i])
        vals = np.concatenate([np.ones(m), -np.ones(m)])
        #: (N, m) transpose of the incidence: gradient = incidence_t @ (f n)
        self.incidence_t = sps.csr_matrix((vals, (cols, rows)), shape=(n, m))
        if network.periodic:
            box = network.box if box is None else np.asarray(box, dtype=float)
            if box.shape != (3, 3) or abs(np.linalg.det(box)) < 1e-12:
                raise DomainError(f"box must be 3 nonsingular box vectors (3x3), got {box!r}")
            self.box = box
            self._offset = network.shifts @ box
        else:
            if box is not None:
                raise DomainError("box is only meaningful for a periodic network")
            self.box = None
            self._offset = None
        self._patterns: dict[bytes, HessianPattern] = {}

    # ------------------------------------------------------------------ geometry
    @property
    def n_nodes(self) -> int:
        return self.network.n_nodes

    def bond_vectors(self, x: np.ndarray) -> np.ndarray:
        d = x[self._j] - x[self._i]
        if self._offset is not None:
            d += self._offset
        return d

    def _extension(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = self.bond_vectors(x)
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        return d, length, length - 1.0

    def in_domain(self, x: np.ndarray) -> bool:
        """Whether every spring extension lies inside the law's open domain."""
        _, _, ext = self._extension(x)
        return bool(np.all(ext > self.lo) and np.all(ext < self.hi))

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, x: np.ndarray, external: np.ndarray | None = None) -> Evaluation:
        """Energy (minus the work of ``external`` forces), gradient and tensions at ``x``.

        Outside the law's domain (or on overflow) the energy is ``inf``.
        """
        d, length, ext = self._extension(x)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            if not (np.all(ext > self.lo) and np.all(ext < self.hi)):
                return Evaluation(np.inf, np.full_like(x, np.nan), np.full(len(ext), np.nan), np.inf)
            e = np.asarray(self._e(ext), dtype=float)
            f = np.asarray(self._f(ext), dtype=float)
            if e.shape != ext.shape:
                e = np.broadcast_to(e, ext.shape)
            energy = float(e.sum())
            # evaluating E(x) = integral of f cancels terms of size ~ (1 + |f|) / k0 (e.g.
            # exp(mu x)/mu - x - 1/mu): count them, or the noise floor is underestimated
            scale = float(np.abs(e).sum() + (len(ext) + np.abs(f).sum()) / self._k0 + np.abs(ext).sum())
            if not np.isfinite(energy) or not np.all(np.isfinite(f)):
                return Evaluation(np.inf, np.full_like(x, np.nan), np.full(len(ext), np.nan), np.inf)
        fn = d * (f / np.where(length > 0, length, 1.0))[:, None]
        grad = np.asarray(self.incidence_t @ fn)
        if external is not None:
            work = float(np.einsum("ij,ij->", external, x))
            energy -= work
            scale += abs(work)
            grad -= external
        return Evaluation(energy, grad, f, scale)

    def energy(self, x: np.ndarray) -> float:
        return self.evaluate(x).energy

    def gradient(self, x: np.ndarray) -> np.ndarray:
        return self.evaluate(x).gradient

    def tension(self, x: np.ndarray) -> np.ndarray:
        """Tension f(l - 1) of every bond."""
        _, _, ext = self._extension(x)
        return np.asarray(self._f(ext), dtype=float)

    def node_energy(self, x: np.ndarray, node: int, external: np.ndarray | None = None) -> Callable:
        """The energy of ``node``'s own bonds (minus the work of its external force) as a
        function of its position alone, every other node held at ``x``: ``y -> (energy,
        gradient (3,), Hessian (3, 3))``, energy ``inf`` outside the law's domain. Where the
        network's energy change is float64 noise (bond forces spanning 1e10), the node's own
        bonds still resolve it."""
        at_i, at_j = np.flatnonzero(self._i == node), np.flatnonzero(self._j == node)
        # y - anchor is the bond vector from the other end (for bonds (i, j): d = x_j - x_i + offset)
        anchor = np.concatenate([x[self._j[at_i]], x[self._i[at_j]]])
        if self._offset is not None:
            anchor[:len(at_i)] += self._offset[at_i]
            anchor[len(at_i):] -= self._offset[at_j]
        load = np.zeros(3) if external is None else np.asarray(external, dtype=float)[node]

        def local(y: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
            d = np.asarray(y, dtype=float) - anchor
            length = np.sqrt(np.einsum("ij,ij->i", d, d))
            ext = length - 1.0
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                if not (np.all(ext > self.lo) and np.all(ext < self.hi)):
                    return np.inf, np.full(3, np.nan), np.full((3, 3), np.nan)
                e = np.broadcast_to(np.asarray(self._e(ext), dtype=float), ext.shape)
                f = np.broadcast_to(np.asarray(self._f(ext), dtype=float), ext.shape)
                k = np.broadcast_to(np.asarray(self._df(ext), dtype=float), ext.shape)
            n = d / length[:, None]
            t = f / length
            hess = np.einsum("b,bi,bj->ij", k - t, n, n) + np.sum(t) * np.eye(3)
            return float(e.sum() - load @ y), n.T @ f - load, hess
        return local

    # ------------------------------------------------------------------ Hessian
    def bond_blocks(self, x: np.ndarray, *, psd: bool = False) -> np.ndarray:
        """Per-bond 3x3 stiffness blocks ``(m, 3, 3)``; ``psd`` drops compressed transverse terms."""
        d, length, ext = self._extension(x)
        f = np.asarray(self._f(ext), dtype=float)
        k = np.asarray(self._df(ext), dtype=float)
        if k.shape != ext.shape:
            k = np.broadcast_to(k, ext.shape)
        n = d / length[:, None]
        t = f / length
        if psd:
            t = np.maximum(t, 0.0)
        blocks = (n * (k - t)[:, None])[:, :, None] * n[:, None, :]
        blocks.reshape(-1, 9)[:, ::4] += t[:, None]          # the diagonal entries 0, 4, 8
        return blocks

    def pattern(self, free: np.ndarray) -> HessianPattern:
        """The (cached) Hessian pattern for a free-node mask."""
        return cached_by_mask(self._patterns, free, lambda m: HessianPattern(self.network.bonds, m))

    def hessian(self, x: np.ndarray, free: np.ndarray | None = None, *, psd: bool = False) -> sps.bsr_matrix:
        """Sparse Hessian over the free nodes (all nodes by default), 3x3 blocks, node-major DOFs."""
        free = np.ones(self.n_nodes, dtype=bool) if free is None else free
        return self.pattern(free).fill(self.bond_blocks(x, psd=psd))


def cached_by_mask(cache: dict, free: np.ndarray, build):
    """``build(free)`` memoised in ``cache`` by the bytes of the boolean mask (a few masks kept)."""
    free = np.asarray(free, dtype=bool)
    key = np.packbits(free).tobytes()
    value = cache.get(key)
    if value is None:
        if len(cache) > 4:
            cache.clear()
        value = cache[key] = build(free)
    return value
