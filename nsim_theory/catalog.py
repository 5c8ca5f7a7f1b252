"""Named force-extension laws with their parameters and domains.

Each entry is data (an expression string, defaults, a domain), so the catalog can be
listed, documented and turned into a :class:`~nsim_theory.laws.Law` the same way a
user's own expression is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["CatalogEntry", "CATALOG", "polynomial_expression"]


@dataclass(frozen=True)
class CatalogEntry:
    name: str
    expression: str
    defaults: dict[str, float] = field(default_factory=dict)
    domain: tuple[float, float] = (-math.inf, math.inf)
    description: str = ""
    closed_form_inverse: bool = True  # f^-1 has a closed form (a fact about the law, checked in tests)


def polynomial_expression(coefficients: dict[str, float]) -> str:
    """``x + a2/2 x^2 + a3/3 x^3 + ...`` (SI Eq. 17) from ``{"a2": .., "a3": ..}``."""
    orders = []
    for name in coefficients:
        if not (name.startswith("a") and name[1:].isdigit() and int(name[1:]) >= 2):
            raise ValueError(f"polynomial coefficients are named a2, a3, ...; got {name!r}")
        orders.append(int(name[1:]))
    return " + ".join(["x"] + [f"a{n}/{n}*x**{n}" for n in sorted(orders)])


CATALOG: dict[str, CatalogEntry] = {e.name: e for e in [
    CatalogEntry("linear", "k*x", {"k": 1.0},
                 description="Hookean spring; no stiffening, so NSIM has no effective force."),
    CatalogEntry("cubic", "x + a3/3*x**3", {"a3": 1.0},
                 description="Odd cubic (same in tension and compression): F_eff = sigma exactly."),
    CatalogEntry("polynomial", polynomial_expression({"a2": 1.0, "a3": 1.0}), {"a2": 1.0, "a3": 1.0},
                 description="SI Eq. 17: x + a2/2 x^2 + a3/3 x^3 + ...; pass any a2, a3, a4, ..."),
    CatalogEntry("exponential", "exp(mu*x) - 1", {"mu": 50.0},
                 description="The paper's spring (SI §2 Eq. 1): stiffness proportional to tension."),
    CatalogEntry("wlc", "1/(4*(1 - x)**2) - 1/4 + x", {}, (-math.inf, 1.0),
                 description="Marko-Siggia worm-like chain (extension in units of the contour length)."),
    CatalogEntry("powerlaw_buckling",
                 "Piecewise((((1 + x)**n - 1)/n, x >= 0), (x/(1 - x/fb), True))",
                 {"n": 3.0, "fb": 1.0},
                 description="Power-law stiffening in tension, buckling (force saturating at -fb) in compression."),
    CatalogEntry("log_stiffening", "Piecewise((x + x**2 + a*x**2*log(1 + x), x >= 0), (x/(1 - x), True))",
                 {"a": 1.0},
                 description="Tension stiffening with a logarithm, buckling in compression: S(k) ~ k^2/(4 a log k) "
                             "is not a power law (a slowly varying factor), yet F_eff/sigma -> 2, slowly.",
                 closed_form_inverse=False),
    CatalogEntry("quintic", "x + a2/2*x**2 + a3/3*x**3 + a5/5*x**5", {"a2": 1.0, "a3": 1.0, "a5": 1.0},
                 description="Quintic polynomial: f^-1 has no closed form.", closed_form_inverse=False),
]}
