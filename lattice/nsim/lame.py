"""The exact linear-elastic control: a contracting sphere inside a clamped spherical shell,
``u = α r + β / r²``, ``σ_rr = A + B / r³`` (:func:`lame_sphere`), with the isotropic moduli of
the FCC spring lattice (:func:`isotropic_moduli`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nsim_theory.errors import DomainError

from ..measure import fcc_elastic_constants

__all__ = ["LameSphere", "lame_sphere", "isotropic_moduli"]


@dataclass(frozen=True, repr=False)
class LameSphere:
    """Linear elasticity of a ball of radius ``a`` shrunk by ``c`` (u(a) = −c a) inside an
    isotropic shell clamped at radius ``R``: ``u = α r + β / r²`` with α = c a³/(R³ − a³),
    β = −α R³ (independent of the moduli), ``σ_rr = 3K α − 4G β / r³ = A + B / r³``,
    ``σ_θθ = 3K α + 2G β / r³``."""

    cell_radius: float
    radius: float
    contraction: float
    bulk: float
    shear: float

    @property
    def alpha(self) -> float:
        a, big = self.cell_radius, self.radius
        return self.contraction * a ** 3 / (big ** 3 - a ** 3)

    @property
    def beta(self) -> float:
        return -self.alpha * self.radius ** 3

    @property
    def A(self) -> float:
        return 3.0 * self.bulk * self.alpha

    @property
    def B(self) -> float:
        return -4.0 * self.shear * self.beta

    def displacement(self, r) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        return self.alpha * r + self.beta / r ** 2

    def sigma_rr(self, r) -> np.ndarray:
        return self.A + self.B / np.asarray(r, dtype=float) ** 3

    def sigma_tt(self, r) -> np.ndarray:
        return self.A - 0.5 * self.B / np.asarray(r, dtype=float) ** 3

    def to_dict(self) -> dict:
        return {"cell_radius": self.cell_radius, "radius": self.radius, "contraction": self.contraction,
                "bulk": self.bulk, "shear": self.shear, "A": self.A, "B": self.B, "alpha": self.alpha,
                "beta": self.beta}


def isotropic_moduli(k0: float) -> tuple[float, float]:
    """Bulk and (Voigt-averaged) shear modulus of the undiluted FCC central-spring lattice of
    spring stiffness ``k0``: K = (C11 + 2 C12)/3, G = (C11 − C12 + 3 C44)/5."""
    c = fcc_elastic_constants(k0)
    return (c["C11"] + 2 * c["C12"]) / 3.0, (c["C11"] - c["C12"] + 3 * c["C44"]) / 5.0


def lame_sphere(cell_radius: float, radius: float, contraction: float, *, bulk: float | None = None,
                shear: float | None = None, k0: float | None = None) -> LameSphere:
    """The Lamé control; moduli given, or from ``k0`` by :func:`isotropic_moduli`."""
    if not 0 < cell_radius < radius:
        raise DomainError(f"need 0 < cell_radius < radius, got {cell_radius}, {radius}")
    if bulk is None or shear is None:
        if k0 is None:
            raise DomainError("give bulk and shear, or k0")
        bulk, shear = isotropic_moduli(k0)
    return LameSphere(float(cell_radius), float(radius), float(contraction), float(bulk), float(shear))
