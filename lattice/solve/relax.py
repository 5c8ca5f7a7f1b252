"""Equilibrium of a network with a rigid, contracted body (force and torque balance).

:func:`relax_body` ramps the body's contraction with :func:`lattice.solve.continuation` over the
reduced-coordinate energy :class:`lattice.network.BodyEnergy` and reads back the node positions,
the body's pose and the net force and torque on it (:class:`BodyResult`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from nsim_theory.errors import DomainError

from ..network import BodyEnergy, RigidBody, SpringEnergy, body_guess
from .loadsteps import continuation
from .results import ContinuationResult, MinimizeResult

__all__ = ["BodyResult", "relax_body"]

#: default load steps: one per this much of the largest principal strain of the body's deformation
_STRAIN_PER_STEP = 0.15


@dataclass(frozen=True, repr=False)
class BodyResult:
    """Equilibrium of a network with a rigid body: the solve, node positions, body pose and balance."""

    solve: MinimizeResult | ContinuationResult
    state: np.ndarray                   # (N + 2, 3) reduced state
    positions: np.ndarray               # (N, 3) node positions
    translation: np.ndarray             # c - X_c
    rotation: np.ndarray                # theta (rotation vector, radians)
    net_force: np.ndarray
    net_torque: np.ndarray
    total_force: float
    total_torque: float
    body_nodes: int
    wall_s: float

    @property
    def success(self) -> bool:
        return bool(self.solve.success)

    @property
    def relative_force(self) -> float:
        """``|net force| / sum_i |t_i|`` (0 at force balance)."""
        return float(np.linalg.norm(self.net_force) / self.total_force) if self.total_force > 0 else 0.0

    @property
    def relative_torque(self) -> float:
        """``|net torque| / sum_i |x_i - c| |t_i|`` (0 at torque balance)."""
        return float(np.linalg.norm(self.net_torque) / self.total_torque) if self.total_torque > 0 else 0.0

    def summary(self) -> dict:
        out = self.solve.summary()
        out.update({"net_force": [float(v) for v in self.net_force],
                    "net_torque": [float(v) for v in self.net_torque],
                    "total_force": self.total_force, "total_torque": self.total_torque,
                    "relative_force": self.relative_force, "relative_torque": self.relative_torque,
                    "body_nodes": self.body_nodes, "body_translation": [float(v) for v in self.translation],
                    "body_rotation_rad": float(np.linalg.norm(self.rotation))})
        return out

    def __repr__(self) -> str:
        return (f"BodyResult(success={self.success}, body_nodes={self.body_nodes}, "
                f"relative_force={self.relative_force:.2e}, relative_torque={self.relative_torque:.2e}, "
                f"wall_s={self.wall_s:.2f})")


def relax_body(energy: SpringEnergy, body: RigidBody, fixed: np.ndarray | None = None, *,
               x0: np.ndarray | None = None, steps: int | None = None, rtol: float = 1e-8,
               atol: float = 1e-12, guess: bool = True,
               callback: Callable[[float, MinimizeResult], None] | None = None,
               **minimize_options) -> BodyResult:
    """Equilibrium of the network with the rigid, contracted ``body`` (force and torque balance).

    ``fixed`` is the network's fixed mask (default its shell); ``x0`` the node positions whose
    fixed rows are prescribed (default the reference); the mean displacement of its body rows
    is the body's initial translation (zero rotation). The contraction is ramped in ``steps``
    load steps by :func:`lattice.solve.continuation` (default one per 15 % of the largest
    principal strain of ``A``); ``guess`` starts each load from :func:`body_guess`, else from
    ``x0`` with the body contracted in place. Non-convergence is ``success=False``.
    """
    t0 = time.perf_counter()
    net = energy.network
    if fixed is None:
        if net.shell is None:
            raise DomainError("give fixed: the network has no shell")
        fixed = net.shell
    be = BodyEnergy(energy, body)
    rfixed = be.fixed(fixed)
    base = net.positions if x0 is None else np.asarray(x0, dtype=float)
    if base.shape != (net.n_nodes, 3):
        raise DomainError(f"x0 must have shape ({net.n_nodes}, 3), got {base.shape}")
    shift = (base[body.nodes] - net.positions[body.nodes]).mean(axis=0)
    strain = float(np.max(np.abs(np.linalg.svd(body.deformation, compute_uv=False) - 1.0)))
    steps = max(1, math.ceil(strain / _STRAIN_PER_STEP)) if steps is None else int(steps)

    def target(s: float) -> np.ndarray:
        return body_guess(be, s, base, shift) if guess else be.state(base, load=s, translation=shift)

    res = continuation(be, target, rfixed, steps=steps, rtol=rtol, atol=atol, callback=callback,
                       **minimize_options)
    y = np.array(res.positions)
    forces = be.body_forces(y)
    c, theta, _ = be.rigid(y)
    x = be.positions(y)
    x.flags.writeable = False
    y.flags.writeable = False
    return BodyResult(res, y, x, c - body.center, theta, forces["net_force"], forces["net_torque"],
                      forces["total_force"], forces["total_torque"], len(body.nodes), time.perf_counter() - t0)
