"""How far a probe's nonlinear neighbourhood reaches: the bonds an equilibrium stiffens, by distance.

Under a point force the bond tensions fall with the distance from the probe; beyond some radius
r* the springs are back in their linear range and the medium responds linearly. Whether a
clamped sphere of radius R stands in for an infinite medium depends on r* against R: where the
stiffened bonds reach the shell, the shell, not the medium, sets the probe's response.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nsim_theory.errors import DomainError

from ..network.energy import SpringEnergy

__all__ = ["NonlinearZone", "nonlinear_zone"]


@dataclass(frozen=True)
class NonlinearZone:
    """The bonds stiffened to ``level`` times the law's k0 (f'(extension) >= level f'(0)) and how
    far from the centre they lie (bond midpoints, reference positions)."""

    level: float
    count: int                       # stiffened bonds
    radii: dict[float, float]        # quantile of the stiffened bonds' distances -> distance (0 if none)
    outer_radius: float              # the farthest bond midpoint from the centre
    outer_fraction: float            # share of the bonds within ``outer_width`` of it that are stiffened
    outer_width: float

    def radius(self, quantile: float = 0.9) -> float:
        """The distance within which ``quantile`` of the stiffened bonds lie."""
        return self.radii[quantile]

    @property
    def reaches_boundary(self) -> bool:
        """Whether any bond near the outermost ones is stiffened (the zone touches the boundary)."""
        return self.outer_fraction > 0.0

    def to_dict(self) -> dict:
        return {"level": self.level, "count": self.count, "radii": {str(q): r for q, r in self.radii.items()},
                "outer_radius": self.outer_radius, "outer_fraction": self.outer_fraction,
                "outer_width": self.outer_width}


def nonlinear_zone(energy: SpringEnergy, positions: np.ndarray, center, *, level: float = 2.0,
                   quantiles=(0.5, 0.9, 0.99, 1.0), outer_width: float = 2.0,
                   softened: bool = False) -> NonlinearZone:
    """The zone of bonds that the equilibrium ``positions`` stiffens to ``level`` x k0, measured
    from ``center`` (a point in the reference frame, e.g. the probe's rest position); with
    ``softened`` also the bonds whose stiffness fell to k0 / ``level`` or below (compressed
    springs of a buckling law): every bond that has left the linear range by that factor.

    The stiffening of a bond is f'(extension) / f'(0) of the energy's law; distances are those of
    the bond midpoints at rest, so the zone is comparable between forces and radii."""
    if not (np.isfinite(level) and level > 1.0):
        raise DomainError(f"level must be a stiffening factor > 1, got {level!r}")
    qs = tuple(float(q) for q in quantiles)
    if not all(0.0 < q <= 1.0 for q in qs):
        raise DomainError(f"quantiles must lie in (0, 1], got {quantiles!r}")
    x = np.asarray(positions, dtype=float)
    rest = energy.network.positions
    if x.shape != rest.shape:
        raise DomainError(f"positions must have the network's shape {rest.shape}, got {x.shape}")
    df = energy.law.np.df
    k0 = float(df(np.zeros(1))[0])
    d = energy.bond_vectors(x)
    extension = np.sqrt(np.einsum("ij,ij->i", d, d)) - 1.0
    ratio = np.asarray(df(extension), dtype=float) / k0
    stiffened = (ratio >= level) | ((ratio <= 1.0 / level) if softened else False)
    bonds = energy.network.bonds
    mid = 0.5 * (rest[bonds[:, 0]] + rest[bonds[:, 1]])
    dist = np.linalg.norm(mid - np.asarray(center, dtype=float), axis=1)
    hot = dist[stiffened]
    radii = {q: (float(np.quantile(hot, q)) if hot.size else 0.0) for q in qs}
    outer = float(dist.max())
    near = dist >= outer - outer_width
    return NonlinearZone(float(level), int(stiffened.sum()), radii, outer, float(stiffened[near].mean()),
                         float(outer_width))
