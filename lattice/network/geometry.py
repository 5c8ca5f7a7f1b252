"""FCC networks of unit-length springs: nodes, bonds, fibre-length disorder, pruning.

Conventions
-----------
Nodes sit on a face-centred cubic lattice with nearest-neighbour distance 1 (cubic
lattice constant ``a = sqrt(2)``). Every node carries integer coordinates ``p`` with
``p.sum()`` even; its position is ``p / sqrt(2)``. A bond joins nearest neighbours
``p`` and ``p + d`` for one of the six line directions :data:`DIRECTIONS`.

A periodic box of ``n`` cubic cells holds ``4 n**3`` nodes; a bond that crosses the box
carries an integer image vector ``shift`` so that its vector is
``x[j] - x[i] + shift @ box`` (rows of ``box`` are the box vectors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sps
from scipy.sparse.csgraph import connected_components

from .._lib.memory import available_memory, gib
from nsim_theory.errors import NsimError

__all__ = ["DIRECTIONS", "LATTICE_CONSTANT", "VOLUME_PER_NODE", "Network", "PruneReport", "GeometryError",
           "fcc_sphere", "fcc_box", "prune", "straight_runs", "check_seed", "check_radius",
           "check_sphere_fits", "check_box_fits"]

#: The six nearest-neighbour line directions of FCC in integer coordinates.
DIRECTIONS = np.array([[1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1], [0, 1, 1], [0, 1, -1]],
                      dtype=np.int64)
#: Cubic lattice constant for nearest-neighbour distance 1.
LATTICE_CONSTANT = math.sqrt(2.0)
#: Volume per node of the undeformed lattice, a**3 / 4 = 1/sqrt(2).
VOLUME_PER_NODE = LATTICE_CONSTANT ** 3 / 4.0
_SCALE = 1.0 / math.sqrt(2.0)


class GeometryError(NsimError, ValueError):
    """A network cannot be built from the arguments given (radius, box size, disorder)."""


@dataclass(frozen=True)
class PruneReport:
    """What :func:`prune` removed, and why."""

    dangling: int = 0        # free nodes with fewer than 3 bonds (removed, iteratively)
    floppy: int = 0          # free nodes whose bonds do not span 3D (coplanar/collinear)
    disconnected: int = 0    # nodes in components not attached to any anchored node
    bonds_removed: int = 0
    rounds: int = 0

    @property
    def nodes_removed(self) -> int:
        return self.dangling + self.floppy + self.disconnected


@dataclass(frozen=True, eq=False)
class Network:
    """An immutable spring network: reference positions, bonds and how it was made.

    Attributes
    ----------
    positions : (N, 3) float
        Reference (rest) positions.
    bonds : (m, 2) int
        Node indices ``(i, j)`` of each spring, ``i`` the node the direction starts from.
    lattice : (N, 3) int
        Integer FCC coordinates (position = lattice / sqrt(2)).
    box : (3, 3) float or None
        Rows are the periodic box vectors; None for an open (spherical) network.
    shifts : (m, 3) int or None
        Periodic image of ``j`` seen from ``i`` in units of the box vectors.
    shell : (N,) bool or None
        The boundary shell of a sphere (the nodes a scene usually fixes).
    radius, fiber_length, dilution, seed
        The construction parameters.
    cut_fiber, cut_dilution : int
        Springs removed by the fibre-length rule and by random dilution.
    pruning : PruneReport
        Nodes and bonds removed as dangling, floppy or disconnected.
    """

    positions: np.ndarray
    bonds: np.ndarray
    lattice: np.ndarray
    box: np.ndarray | None = None
    shifts: np.ndarray | None = None
    shell: np.ndarray | None = None
    radius: float | None = None
    fiber_length: int | None = None
    dilution: float = 0.0
    seed: int | None = None
    cut_fiber: int = 0
    cut_dilution: int = 0
    pruning: PruneReport = field(default_factory=PruneReport)

    def __post_init__(self) -> None:
        for name in ("positions", "bonds", "lattice", "box", "shifts", "shell"):
            arr = getattr(self, name)
            if arr is not None:
                arr.flags.writeable = False

    @property
    def n_nodes(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_bonds(self) -> int:
        return int(self.bonds.shape[0])

    @property
    def periodic(self) -> bool:
        return self.box is not None

    def degree(self) -> np.ndarray:
        """Number of bonds at each node."""
        return np.bincount(self.bonds.ravel(), minlength=self.n_nodes)

    def bond_vectors(self, positions: np.ndarray | None = None, box: np.ndarray | None = None) -> np.ndarray:
        """Vectors ``x[j] - x[i]`` (plus the periodic image) of every bond."""
        x = self.positions if positions is None else positions
        d = x[self.bonds[:, 1]] - x[self.bonds[:, 0]]
        if self.shifts is not None:
            d = d + self.shifts @ (self.box if box is None else box)
        return d

    def fingerprint(self) -> bytes:
        """The bytes that define the network (same seed, same bytes)."""
        parts = [self.positions, self.bonds, self.lattice]
        parts += [a for a in (self.box, self.shifts, self.shell) if a is not None]
        return b"".join(np.ascontiguousarray(a).tobytes() for a in parts)

    def summary(self) -> dict:
        """Plain numbers for logs and JSON."""
        return {"nodes": self.n_nodes, "bonds": self.n_bonds, "periodic": self.periodic,
                "radius": self.radius, "fiber_length": self.fiber_length, "dilution": self.dilution,
                "seed": self.seed, "cut_fiber": self.cut_fiber, "cut_dilution": self.cut_dilution,
                "pruned_dangling": self.pruning.dangling, "pruned_floppy": self.pruning.floppy,
                "pruned_disconnected": self.pruning.disconnected,
                "pruned_bonds": self.pruning.bonds_removed}


# --------------------------------------------------------------------------- helpers
def _check_disorder(fiber_length: int | None, dilution: float) -> None:
    if fiber_length is not None:
        if isinstance(fiber_length, bool) or int(fiber_length) != fiber_length or fiber_length < 1:
            raise GeometryError(f"fiber_length must be a positive integer (edges per straight run), "
                                f"got {fiber_length!r}; pass None for no fibre cuts")
    if not (isinstance(dilution, (int, float)) and 0.0 <= dilution < 1.0):
        raise GeometryError(f"dilution is a probability in [0, 1), got {dilution!r}")


def _rng(seed: int | np.random.Generator | None) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    check_seed(seed, GeometryError)
    return np.random.default_rng(seed)


def check_seed(seed, error: type[Exception] = GeometryError) -> None:
    """Refuse, as ``error``, a seed numpy's generators cannot take: a network seed is None or an
    integer >= 0 (numpy raises a bare ValueError deep in SeedSequence otherwise)."""
    if seed is None:
        return
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise error(f"a seed is an integer >= 0, got {seed!r}")


def _line_coordinates(lattice: np.ndarray, bonds: np.ndarray, direction_index: np.ndarray,
                      period: int | None) -> tuple[np.ndarray, np.ndarray]:
    """For every bond: a line label (unique per straight line and direction) and its
    position ``t`` along the line (the start node's coordinate on the direction's axis)."""
    p = lattice[bonds[:, 0]]
    d = DIRECTIONS[direction_index]
    axis = np.argmax(d != 0, axis=1)                   # first nonzero component of d
    t = p[np.arange(len(p)), axis]
    key = p - t[:, None] * d
    if period is not None:
        key = np.mod(key, period)
        t = np.mod(t, period)
    full = np.column_stack([direction_index, key])
    _, label = np.unique(full, axis=0, return_inverse=True)
    return label.ravel(), t


def _fiber_cuts(lattice: np.ndarray, bonds: np.ndarray, direction_index: np.ndarray,
                fiber_length: int, rng: np.random.Generator, period: int | None) -> np.ndarray:
    """Boolean mask of the bonds cut by the fibre-length rule of SI §2.

    Open network: on every straight line one spring is removed every ``L_f + 1`` edges,
    starting from a random phase, so no straight run exceeds ``L_f`` edges. Periodic
    box (lines close after ``P`` edges): ``ceil(P / (L_f + 1))`` cuts spread as evenly
    as integers allow from a random phase, which keeps every run, wrap included, at
    most ``L_f`` long (exactly the open rule when ``L_f + 1`` divides ``P``).
    """
    label, t = _line_coordinates(lattice, bonds, direction_index, period)
    n_lines = int(label.max()) + 1 if len(label) else 0
    step = fiber_length + 1
    if period is None:
        phase = rng.integers(0, step, size=n_lines)
        return np.mod(t - phase[label], step) == 0
    count = -(-period // step)
    phase = rng.integers(0, period, size=n_lines)
    # position of t relative to the phase, and whether it is one of the even cuts
    rel = np.mod(t - phase[label], period)
    cut_positions = (np.arange(count) * period) // count
    is_cut = np.zeros(period, dtype=bool)
    is_cut[cut_positions] = True
    return is_cut[rel]


def _finish(lattice: np.ndarray, bonds: np.ndarray, direction_index: np.ndarray, *,
            fiber_length: int | None, dilution: float, rng: np.random.Generator,
            period: int | None) -> tuple[np.ndarray, int, int]:
    keep = np.ones(len(bonds), dtype=bool)
    n_fiber = n_dil = 0
    if fiber_length is not None:
        cut = _fiber_cuts(lattice, bonds, direction_index, int(fiber_length), rng, period)
        n_fiber = int(cut.sum())
        keep &= ~cut
    if dilution > 0:
        cut = rng.random(len(bonds)) < dilution
        n_dil = int((cut & keep).sum())
        keep &= ~cut
    return keep, n_fiber, n_dil


# --------------------------------------------------------------------------- builders
#: bytes a builder allocates per node at its peak (tracemalloc over spheres and boxes of many
#: sizes, docs/lattice.md), with a margin
BUILD_BYTES_PER_NODE = 2560


def check_radius(radius: float) -> None:
    """Refuse a sphere radius no network can have (:class:`GeometryError`): finite and >= 2 lattice units."""
    if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius >= 2.0):
        raise GeometryError(f"radius must be a finite number >= 2 lattice units, got {radius!r}")


def check_sphere_fits(radius: float) -> None:
    """Refuse (:class:`GeometryError`) a sphere whose construction alone needs more memory than is free."""
    _check_fits(4.0 / 3.0 * math.pi * float(radius) ** 3.0 / VOLUME_PER_NODE if radius < 1e100 else math.inf,
                f"a sphere of radius {radius:g}")


def check_box_fits(n: int) -> None:
    """Refuse (:class:`GeometryError`) a periodic box of ``n**3`` cells that does not fit in memory."""
    _check_fits(4.0 * float(n) ** 3.0 if n < 1e100 else math.inf, f"a box of {float(n):g}^3 cells")


def _check_fits(nodes: float, what: str) -> None:
    """Refuse, before allocating, a network whose construction alone exceeds the memory free now."""
    need = nodes * BUILD_BYTES_PER_NODE
    have = available_memory()
    if not math.isfinite(need):
        raise GeometryError(f"{what} has more than 1e300 nodes: no machine can build it")
    if need > have:
        raise GeometryError(f"{what} has about {nodes:.3g} nodes: building it needs about {gib(need)}, "
                            f"more than the {gib(have)} free on this machine (minimising it needs more)")


def fcc_sphere(radius: float, *, fiber_length: int | None = None, dilution: float = 0.0,
               seed: int | np.random.Generator | None = None, shell_width: float = 1.0,
               prune_floppy: bool = True) -> Network:
    """All FCC nodes within ``radius`` of a node at the origin, nearest-neighbour bonds.

    Parameters
    ----------
    radius
        Sphere radius in lattice units (nearest-neighbour distance 1); the paper uses 25.5.
    fiber_length
        ``L_f`` of SI §2: no straight run of aligned springs longer than this survives.
    dilution
        Probability of removing each remaining spring at random.
    seed
        Seed or Generator; the same seed gives the same network, byte for byte.
    shell_width
        Nodes farther than ``radius - shell_width`` from the centre form ``shell``.
    prune_floppy
        Remove dangling, floppy and disconnected parts (anchored on the shell); see :func:`prune`.
    """
    check_radius(radius)
    if not 0 < shell_width < radius:
        raise GeometryError(f"shell_width must lie in (0, radius), got {shell_width!r}")
    _check_disorder(fiber_length, dilution)
    check_sphere_fits(radius)
    rng = _rng(seed)
    m = int(math.ceil(radius * math.sqrt(2.0))) + 1
    ax = np.arange(-m, m + 1)
    g = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
    g = g[(g.sum(axis=1) % 2) == 0]
    g = g[(g.astype(float) ** 2).sum(axis=1) * 0.5 <= radius * radius * (1 + 1e-12)]
    lattice = np.ascontiguousarray(g, dtype=np.int64)
    n = len(lattice)
    side = 2 * m + 3
    index = np.full((side, side, side), -1, dtype=np.int64)
    index[tuple((lattice + m + 1).T)] = np.arange(n)
    bi, bj, bd = [], [], []
    for k, d in enumerate(DIRECTIONS):
        q = lattice + d + m + 1
        j = index[tuple(q.T)]
        ok = j >= 0
        bi.append(np.nonzero(ok)[0]); bj.append(j[ok]); bd.append(np.full(ok.sum(), k))
    bonds = np.column_stack([np.concatenate(bi), np.concatenate(bj)]).astype(np.int64)
    dirs = np.concatenate(bd)
    keep, n_fiber, n_dil = _finish(lattice, bonds, dirs, fiber_length=fiber_length,
                                   dilution=dilution, rng=rng, period=None)
    positions = lattice * _SCALE
    shell = np.linalg.norm(positions, axis=1) > radius - shell_width
    net = Network(positions=positions, bonds=bonds[keep], lattice=lattice, shell=shell,
                  radius=float(radius), fiber_length=fiber_length, dilution=float(dilution),
                  seed=seed if isinstance(seed, int) else None, cut_fiber=n_fiber, cut_dilution=n_dil)
    return prune(net, anchored=shell) if prune_floppy else net


def fcc_box(n: int, *, fiber_length: int | None = None, dilution: float = 0.0,
            seed: int | np.random.Generator | None = None, prune_floppy: bool = True) -> Network:
    """A periodic box of ``n x n x n`` cubic FCC cells (``4 n**3`` nodes).

    The box vectors are ``n * sqrt(2)`` times the unit vectors; deform the box through
    :func:`lattice.network.deform_box` (Lees-Edwards in the paper's words).
    """
    if isinstance(n, bool) or int(n) != n or n < 2:
        raise GeometryError(f"a periodic box needs n >= 2 cubic cells per side, got {n!r}")
    n = int(n)
    _check_disorder(fiber_length, dilution)
    check_box_fits(n)
    rng = _rng(seed)
    period = 2 * n
    ax = np.arange(period)
    g = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
    lattice = np.ascontiguousarray(g[(g.sum(axis=1) % 2) == 0], dtype=np.int64)
    index = np.full((period,) * 3, -1, dtype=np.int64)
    index[tuple(lattice.T)] = np.arange(len(lattice))
    bi, bj, bs, bd = [], [], [], []
    for k, d in enumerate(DIRECTIONS):
        q = lattice + d
        shift = np.floor_divide(q, period)
        j = index[tuple(np.mod(q, period).T)]
        bi.append(np.arange(len(lattice))); bj.append(j); bs.append(shift)
        bd.append(np.full(len(lattice), k))
    bonds = np.column_stack([np.concatenate(bi), np.concatenate(bj)]).astype(np.int64)
    shifts = np.concatenate(bs).astype(np.int64)
    dirs = np.concatenate(bd)
    keep, n_fiber, n_dil = _finish(lattice, bonds, dirs, fiber_length=fiber_length,
                                   dilution=dilution, rng=rng, period=period)
    box = np.eye(3) * (n * LATTICE_CONSTANT)
    net = Network(positions=lattice * _SCALE, bonds=bonds[keep], lattice=lattice, box=box,
                  shifts=shifts[keep], fiber_length=fiber_length, dilution=float(dilution),
                  seed=seed if isinstance(seed, int) else None, cut_fiber=n_fiber, cut_dilution=n_dil)
    return prune(net) if prune_floppy else net


# --------------------------------------------------------------------------- pruning
def _span_deficient(net: Network, alive_bonds: np.ndarray, n: int) -> np.ndarray:
    """Nodes whose bond directions do not span 3D (smallest eigenvalue of sum n n^T ~ 0)."""
    b = net.bonds[alive_bonds]
    d = net.bond_vectors()[alive_bonds]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    outer = (d[:, :, None] * d[:, None, :]).reshape(-1, 9)
    acc = np.zeros((n, 9))
    for col in range(2):
        for c in range(9):
            acc[:, c] += np.bincount(b[:, col], weights=outer[:, c], minlength=n)
    lam = np.linalg.eigvalsh(acc.reshape(n, 3, 3))[:, 0]
    return lam < 1e-8


def prune(net: Network, anchored: np.ndarray | None = None) -> Network:
    """Remove the parts of a network that would make its stiffness matrix singular.

    Iterates until nothing changes: free (non-anchored) nodes with fewer than three
    bonds are *dangling*; free nodes whose bonds do not span three dimensions are
    *floppy*; nodes in a connected component holding no anchored node are
    *disconnected* (for a periodic box with no anchors, every component but the largest).
    This is a necessary local rigidity test, not a full rigidity percolation (pebble
    game) analysis; at the fibre lengths of the paper it leaves no zero mode.

    Returns a new :class:`Network` (nodes renumbered, order kept) with ``pruning`` set.
    """
    n = net.n_nodes
    anchored = np.zeros(n, dtype=bool) if anchored is None else np.asarray(anchored, dtype=bool)
    if anchored.shape != (n,):
        raise GeometryError(f"anchored must be a boolean mask of length {n}")
    alive = np.ones(n, dtype=bool)
    alive_b = np.ones(net.n_bonds, dtype=bool)
    dangling = floppy = disconnected = rounds = 0
    while True:
        rounds += 1
        changed = False
        b = net.bonds
        deg = np.bincount(b[alive_b].ravel(), minlength=n)
        bad = alive & ~anchored & (deg < 3)
        if bad.any():
            dangling += int(bad.sum()); alive &= ~bad; changed = True
        else:
            sd = alive & ~anchored & _span_deficient(net, alive_b, n)
            if sd.any():
                floppy += int(sd.sum()); alive &= ~sd; changed = True
        alive_b &= alive[b[:, 0]] & alive[b[:, 1]]
        if not changed:
            live_b = b[alive_b]
            graph = sps.coo_matrix((np.ones(len(live_b)), (live_b[:, 0], live_b[:, 1])), shape=(n, n))
            _, comp = connected_components(graph, directed=False)
            if anchored.any():
                good = np.zeros(comp.max() + 1, dtype=bool)
                good[comp[anchored & alive]] = True
            else:
                sizes = np.bincount(comp[alive], minlength=comp.max() + 1)
                good = np.zeros(comp.max() + 1, dtype=bool)
                if sizes.size:
                    good[np.argmax(sizes)] = True
            lost = alive & ~good[comp]
            if lost.any():
                disconnected += int(lost.sum()); alive &= ~lost
                alive_b &= alive[b[:, 0]] & alive[b[:, 1]]
                continue
            break
    removed_b = int(net.n_bonds - alive_b.sum())
    report = PruneReport(dangling, floppy, disconnected, removed_b, rounds)
    if alive.all() and removed_b == 0:
        return replace(net, pruning=report)
    new_index = np.cumsum(alive) - 1
    return replace(
        net,
        positions=net.positions[alive].copy(), lattice=net.lattice[alive].copy(),
        bonds=new_index[net.bonds[alive_b]],
        shifts=None if net.shifts is None else net.shifts[alive_b].copy(),
        shell=None if net.shell is None else net.shell[alive].copy(),
        pruning=report,
    )


def straight_runs(net: Network) -> np.ndarray:
    """Lengths (in edges) of every maximal straight run of consecutive aligned bonds.

    Used to check the fibre-length rule: with ``fiber_length=L`` no run exceeds ``L``.
    In a periodic box a run never cut counts as the full line period.
    """
    lat = net.lattice
    d = lat[net.bonds[:, 1]] - lat[net.bonds[:, 0]]
    period = None
    if net.periodic:
        period = int(round(net.box[0, 0] / LATTICE_CONSTANT)) * 2
        d = d + net.shifts * period
    match = (d[:, None, :] == DIRECTIONS[None]).all(-1) | (d[:, None, :] == -DIRECTIONS[None]).all(-1)
    dir_idx = np.argmax(match, axis=1)
    flip = (d == -DIRECTIONS[dir_idx]).all(1)
    b = net.bonds.copy()
    b[flip] = b[flip][:, ::-1]
    label, t = _line_coordinates(lat, b, dir_idx, period)
    runs = []
    order = np.lexsort((t, label))
    label, t = label[order], t[order]
    # a run breaks where the label changes or t jumps by more than 1
    brk = np.ones(len(t), dtype=bool)
    brk[1:] = (label[1:] != label[:-1]) | (t[1:] != t[:-1] + 1)
    starts = np.nonzero(brk)[0]
    lengths = np.diff(np.append(starts, len(t)))
    if period is not None:
        # merge the run ending at t = period-1 with the run starting at t = 0 on the same line
        first_of_line = np.ones(len(starts), dtype=bool)
        first_of_line[1:] = label[starts[1:]] != label[starts[:-1]]
        ends = np.append(starts[1:], len(t)) - 1
        lengths = lengths.astype(np.int64)
        line_start = np.nonzero(first_of_line)[0]
        for k, s in enumerate(line_start):
            e = line_start[k + 1] - 1 if k + 1 < len(line_start) else len(starts) - 1
            if t[starts[s]] == 0 and t[ends[e]] == period - 1:
                if s == e:
                    lengths[s] = period
                else:
                    lengths[s] += lengths[e]
                    lengths[e] = 0
        lengths = lengths[lengths > 0]
    runs.append(lengths)
    return np.concatenate(runs) if runs else np.zeros(0, dtype=np.int64)
