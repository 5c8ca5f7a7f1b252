"""Equilibrium node by node: the one definition of the local residual.

``max_local_residual`` is the largest, over free nodes with bonds, of

    |net force on node i| / max(largest |tension| among node i's bonds, floor)

-- equilibrium measured against each node's own force scale, so the far field (forces orders
of magnitude below the cell's) counts as much as the cell. The minimiser uses it as a
convergence test (:func:`lattice.solve.minimize`, ``local_rtol``, with the floor
``atol / local_rtol``: no node is asked for less than ``atol``); the scenes report it
(:func:`lattice.nsim.max_local_residual`) with the floor of the minimiser's defaults,
:data:`DEFAULT_FLOOR`, so they report the number the minimiser tested. Without a floor a
network at rest would read rounding noise over rounding noise, a number of order one.
Rows without bonds (a rigid body's pose) are left to their own balance checks.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["local_residual_function", "local_residuals_function", "max_local_residual", "DEFAULT_FLOOR"]

#: ``atol / local_rtol`` at the minimiser's defaults (1e-12 / 1e-6): the force scale below which
#: a node's bonds count as carrying nothing
DEFAULT_FLOOR = 1e-6


def _bonds_of(energy) -> np.ndarray | None:
    """The ``(m, 2)`` bonds whose tensions ``energy.evaluate`` returns (duck-typed: a
    :class:`~lattice.network.SpringEnergy`, or a wrapper holding one as ``inner`` such as
    ``BodyEnergy``)."""
    for e in (energy, getattr(energy, "inner", None)):
        bonds = getattr(getattr(e, "network", None), "bonds", None)
        if bonds is not None:
            return np.asarray(bonds)
    return None


def local_residual_function(energy, free: np.ndarray, floor: float = 0.0) -> Callable:
    """``ev -> max over free nodes with bonds of |g_i| / max(max_b |f_b|, floor)`` for an
    :class:`~lattice.network.Evaluation` ``ev`` of ``energy`` (its ``gradient`` and
    ``tension``); the bond structure is sorted once, so the call is cheap inside a solver loop.
    A node whose bonds carry no force has residual 0 if its net force is 0, else ``inf``
    (with ``floor = 0``)."""
    per_node = local_residuals_function(energy, free, floor)

    def local(ev) -> float:
        q = per_node(ev)[1]
        return float(np.max(q)) if q.size else 0.0
    return local


def local_residuals_function(energy, free: np.ndarray, floor: float = 0.0) -> Callable:
    """``ev -> (nodes, residuals)``: the local residual of every free node with bonds (the
    quantity :func:`local_residual_function` takes the maximum of)."""
    free = np.asarray(free, dtype=bool)
    bonds = _bonds_of(energy)
    none = (np.zeros(0, dtype=int), np.zeros(0))
    if bonds is None or bonds.size == 0:
        return lambda ev: none
    m = len(bonds)
    ends = bonds.T.ravel()                                   # i of every bond, then j
    keep = free[ends] if ends.max() < len(free) else np.zeros(len(ends), bool)
    ends, which = ends[keep], np.tile(np.arange(m), 2)[keep]
    order = np.argsort(ends, kind="stable")
    ends, which = ends[order], which[order]
    if ends.size == 0:
        return lambda ev: none
    starts = np.flatnonzero(np.concatenate([[True], ends[1:] != ends[:-1]]))
    nodes = ends[starts]
    floor = float(floor)

    def residuals(ev) -> tuple[np.ndarray, np.ndarray]:
        scale = np.maximum.reduceat(np.abs(ev.tension[which]), starts)
        g = ev.gradient[nodes]
        gn = np.sqrt(np.einsum("ij,ij->i", g, g))
        scale = np.maximum(scale, floor)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            q = np.where(scale > 0, gn / np.where(scale > 0, scale, 1.0), np.where(gn > 0, np.inf, 0.0))
        return nodes, q
    return residuals


def max_local_residual(energy, x: np.ndarray, fixed: np.ndarray, *, external: np.ndarray | None = None,
                       floor: float = DEFAULT_FLOOR) -> float:
    """The local residual (module docstring) of ``energy`` at positions ``x``, over the nodes
    not in ``fixed``, with optional external forces."""
    ev = energy.evaluate(np.asarray(x, dtype=float), external)
    return local_residual_function(energy, ~np.asarray(fixed, dtype=bool), floor)(ev)
