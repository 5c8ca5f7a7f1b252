"""The NSIM scenes' presets (``paper``, ``default``, ``quick``), a preset with overrides applied
(:func:`preset_params`), and the refusal of parameters that cannot work before a long run
(:func:`validate_params`).
"""

from __future__ import annotations

import math

from nsim_theory.errors import DomainError

from ..network import check_box_fits, check_sphere_fits
from ..nsim import BOUNDARIES
from .checks import check_ellipsoid_cell, check_pinned_sphere, check_prestrain

__all__ = ["PRESETS", "preset_params", "validate_params"]


#: scene -> preset -> parameters. ``paper`` = the SI's; ``default`` = the smallest setting the
#: convergence study (docs/nsim3d.md) shows still resolves the paper's claims; ``quick`` = tests.
#: Shared keys: ``mu`` and ``fiber_length`` (the spring law exp(mu x) - 1 and the network),
#: ``realisations``, ``reference_target`` and ``reference_radius`` (the reference curve: at most
#: ``realisations`` per force, fewer where the standard error of ln k_nl reaches
#: ``reference_target`` -- 0 runs all of them at every force, the paper's fixed count), ``box`` and ``strains``
#: (the isotropic macro calibration box and its number of strain steps); the reference curve's
#: ``boundary``: its shell clamped (the paper's) or on an unbounded linear exterior (lattice.nsim.BOUNDARIES).
PRESETS: dict[str, dict[str, dict]] = {
    "reference-curve": {
        "paper": dict(radius=25.5, mu=50.0, fiber_length=10, realisations=20,
                      reference_target=0.0, boundary="clamped"),
        "default": dict(radius=12.0, mu=50.0, fiber_length=10, realisations=4,
                      reference_target=0.0, boundary="clamped"),
        "quick": dict(radius=6.0, mu=50.0, fiber_length=5, realisations=2,
                      reference_target=0.0, boundary="clamped"),
    },
    "macro-calibration": {
        "paper": dict(box=40, mu=50.0, fiber_length=10, strains=30, realisations=20, reference_target=0.0,
                      reference_radius=25.5),
        "default": dict(box=8, mu=50.0, fiber_length=10, strains=30, realisations=4, reference_target=0.0,
                        reference_radius=12.0),
        "quick": dict(box=3, mu=50.0, fiber_length=5, strains=16, realisations=2, reference_target=0.0,
                      reference_radius=6.0),
    },
    "homogeneous-prestrain": {
        "paper": dict(radius=15.5, mu=100.0, fiber_length=12, prestrains=(0.003, 0.01, 0.02, 0.04, 0.07, 0.1),
                      probes=40, margin=5.0, realisations=20, reference_target=0.0, reference_radius=15.5, box=40,
                      strains=30),
        "default": dict(radius=12.0, mu=100.0, fiber_length=12, prestrains=(0.003, 0.01, 0.02, 0.04, 0.07, 0.1),
                        probes=30, margin=4.0, realisations=4, reference_target=0.0, reference_radius=12.0, box=8,
                        strains=30),
        "quick": dict(radius=6.0, mu=100.0, fiber_length=5, prestrains=(0.01, 0.03, 0.06), probes=10,
                      margin=2.0, realisations=2, reference_target=0.0, reference_radius=6.0, box=3, strains=16),
    },
    "pinned-sphere": {
        "paper": dict(radius=25.5, contraction=0.55, cell_radius=5.1, mu=50.0, fiber_length=22, probes=1000,
                      margin=5.0, realisations=20, reference_target=0.0, reference_radius=25.5, box=40, strains=30,
                      linear_control=True),
        # the paper's geometry scaled by R/25.5 (cell 5.1 -> 2.4, margin 5 -> 2.4): with the paper's
        # 5.1 cell at R = 12 bonds reach 1e10 and 397 of 400 probes leave the reference curve.
        # Convergence study (docs/nsim3d.md, 3 seeds per row): with 400 probes the decay exponent's
        # interval separates from the linear control's in 3 of 3 seeds at R = 10, 12 and 16 (150
        # probes: 2 of 3 at every R up to 20.5); at R = 10 the exponent is still flattened (1.16
        # against 1.71-1.73 at R = 12-16), so R = 12 with 400 probes
        "default": dict(radius=12.0, contraction=0.55, cell_radius=2.4, mu=50.0, fiber_length=10, probes=400,
                        margin=2.4, realisations=4, reference_target=0.0, reference_radius=12.0, box=8, strains=30,
                        linear_control=True),
        "quick": dict(radius=8.0, contraction=0.3, cell_radius=2.6, mu=50.0, fiber_length=6, probes=40,
                      margin=1.5, realisations=2, reference_target=0.0, reference_radius=6.0, box=3, strains=16,
                      linear_control=True),
    },
    "ellipsoid-cell": {
        "paper": dict(radius=25.5, contraction=0.5, semi_axes=(7.1, 1.4, 1.4), mu=50.0, fiber_length=10,
                      probes=-1, margin=5.0, realisations=20, reference_target=0.0, reference_radius=25.5, box=40,
                      strains=30,
                      baseline=True, linear_control=True),
        # measured (docs/nsim3d.md, "Ellipsoid default"): at R = 15.5 the probes nearest the tips
        # leave the reference (bonds at 3e5) and NSIM's decay along the axis is -2.4 against the
        # true 4.3; at R = 20.5 NSIM follows it (3.26 vs 3.15) and Fig. 3c holds (398 k0 vs 1.05)
        "default": dict(radius=20.5, contraction=0.5, semi_axes=(7.1, 1.4, 1.4), mu=50.0, fiber_length=10,
                        probes=-1, margin=4.0, realisations=4, reference_target=0.0, reference_radius=12.0, box=8,
                        strains=30,
                        baseline=True, linear_control=True),
        "quick": dict(radius=8.0, contraction=0.3, semi_axes=(3.6, 1.2, 1.2), mu=50.0, fiber_length=6,
                      probes=-1, margin=1.5, realisations=2, reference_target=0.0, reference_radius=6.0, box=3,
                      strains=16,
                      baseline=True, linear_control=True),
    },
}


def preset_params(scene: str, preset: str = "default", overrides: dict | None = None) -> tuple[dict, dict]:
    """(scene parameters, law parameters): the preset with ``overrides`` applied; override keys
    the preset does not know are the spring law's parameters (e.g. ``a`` of ``exp(a*x) - 1``)."""
    if scene not in PRESETS:
        raise DomainError(f"unknown scene {scene!r}; scenes: {', '.join(PRESETS)}")
    if preset not in PRESETS[scene]:
        raise DomainError(f"unknown preset {preset!r}; presets: {', '.join(PRESETS[scene])}")
    p = dict(PRESETS[scene][preset])
    law_params = {}
    for k, v in (overrides or {}).items():
        if k in p:
            old = p[k]
            if isinstance(old, bool):
                p[k] = bool(v)
            elif isinstance(old, int) and math.isfinite(float(v)) and float(v) == int(float(v)):
                p[k] = int(v)
            elif isinstance(old, (tuple, list)):
                vals = tuple(float(x) for x in (v if isinstance(v, (tuple, list)) else (v,)))
                if k == "semi_axes" and len(vals) != 3:
                    raise DomainError(f"semi_axes needs three numbers (a,b,c), got {len(vals)}")
                p[k] = vals
            elif isinstance(old, str):
                p[k] = str(v)
            elif isinstance(v, (tuple, list)):
                raise DomainError(f"parameter {k} takes one number, got {len(v)}")
            else:
                p[k] = float(v)
        else:
            law_params[k] = v
    return p, law_params


def validate_params(p: dict) -> None:
    """Refuse bad parameters before the (long) reference and calibration run: the scene's own
    geometry checks (:mod:`lattice.scenes.checks`) on the preset's values."""
    for key in ("radius", "reference_radius"):
        if key in p and not p[key] >= 2:
            raise DomainError(f"{key} must be >= 2 lattice units, got {p[key]!r}")
        if key in p:
            check_sphere_fits(p[key])       # before a reference runs for minutes beside it
    if "cell_radius" in p:
        check_pinned_sphere(p["radius"], p["contraction"], p["cell_radius"], margin=p["margin"], probes=p["probes"])
    elif "semi_axes" in p:
        check_ellipsoid_cell(p["radius"], p["contraction"], p["semi_axes"], margin=p["margin"], probes=p["probes"])
    for strain in p.get("prestrains", ()):
        check_prestrain(p["radius"], strain, margin=p["margin"], probes=p["probes"])
    for key in ("box", "realisations", "strains"):
        if key in p and not (math.isfinite(p[key]) and int(p[key]) == p[key] and p[key] >= (2 if key != "strains" else 8)):
            raise DomainError(f"{key} must be an integer >= {2 if key != 'strains' else 8}, got {p[key]!r}")
    if "box" in p:
        check_box_fits(p["box"])
    if "boundary" in p and p["boundary"] not in BOUNDARIES:
        raise DomainError(f"boundary must be one of {', '.join(BOUNDARIES)}; got {p['boundary']!r}")
    if "mu" in p and not p["mu"] > 0:
        raise DomainError(f"mu must be positive, got {p['mu']!r}")
    if "reference_target" in p and not (math.isfinite(p["reference_target"]) and p["reference_target"] >= 0):
        raise DomainError(f"reference_target must be a number >= 0 (0: every realisation runs every force), "
                          f"got {p['reference_target']!r}")
