"""The scenes by name: one :class:`SceneEntry` per scene in :data:`REGISTRY`, carrying its
description, its NSIM runner, its builder and its geometry check. :func:`check_scene` refuses a
builder's parameters before any work; :func:`run_scene` runs a scene at a preset.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from nsim_theory import Law, as_law
from nsim_theory.errors import DomainError

from ..network import check_seed
from ..nsim import theory_reference
from .builders import ellipsoid_cell, homogeneous_prestrain, pinned_sphere
from .checks import check_ellipsoid_cell, check_pinned_sphere, check_prestrain
from .presets import preset_params, validate_params
from .results import SceneRun
from .runners import (run_ellipsoid_cell, run_homogeneous_prestrain, run_macro_calibration,
                      run_pinned_sphere, run_reference_curve)

__all__ = ["SceneEntry", "REGISTRY", "SCENES", "scene_entry", "check_scene", "run_scene",
           "refuse_law_nsim_cannot_use", "STIFFENING_TOLERANCE"]


@dataclass(frozen=True)
class SceneEntry:
    """One scene: its name, a one-line description, its runner (``runner(p, law, seed, cache_dir,
    timings, workers)``, :mod:`lattice.scenes.runners`), and for a scene that builds one network its
    builder (:mod:`lattice.scenes.builders`) with the geometry check (:mod:`lattice.scenes.checks`)
    that :func:`check_scene` calls on the builder's ``check_args``. ``calibrates``: the scene
    calibrates NSIM on the law (every scene but the reference curve, which only measures), so it
    needs a law whose odd part stiffens."""

    name: str
    description: str
    runner: Callable[..., tuple]
    builder: Callable[..., Any] | None = None
    check: Callable[..., None] | None = None
    check_args: tuple[str, ...] = ()
    calibrates: bool = True


#: scene name -> its record
REGISTRY: dict[str, SceneEntry] = {e.name: e for e in (
    SceneEntry("homogeneous-prestrain",
               "SI §3.1 / Fig. 6: shell held at strain diag(g,-g/2,-g/2) along (111), a series of g",
               run_homogeneous_prestrain, homogeneous_prestrain, check_prestrain, ("radius", "strain")),
    SceneEntry("pinned-sphere", "SI §3.2 / Fig. 7: a pinned ball shrunk inside a clamped sphere",
               run_pinned_sphere, pinned_sphere, check_pinned_sphere, ("radius", "contraction", "cell_radius")),
    SceneEntry("ellipsoid-cell",
               "Fig. 3: a rigid ellipsoidal cell contracted along (111), force and torque balanced",
               run_ellipsoid_cell, ellipsoid_cell, check_ellipsoid_cell, ("radius", "contraction", "semi_axes")),
    SceneEntry("reference-curve", "SI §2: the remote k_nl(F) of an unstressed network over realisations",
               run_reference_curve, calibrates=False),
    SceneEntry("macro-calibration",
               "SI §3.4 / Fig. 8: a periodic box under isotropic, uniaxial, volume-conserving strain",
               run_macro_calibration),
)}

#: scene name -> builder, for the scenes that build one network (what a sweep runs)
SCENES: dict[str, Callable[..., Any]] = {name: e.builder for name, e in REGISTRY.items() if e.builder is not None}


def scene_entry(scene: str | Callable[..., Any]) -> SceneEntry | None:
    """The record of ``scene``, a name of :data:`REGISTRY` or a builder of :data:`SCENES`; None for
    anything else (e.g. a ``"module:function"`` scene of a sweep)."""
    if isinstance(scene, str):
        return REGISTRY.get(scene)
    return next((e for e in REGISTRY.values() if e.builder is not None and e.builder is scene), None)


def check_scene(scene: str | Callable[..., Any], params: dict) -> None:
    """Refuse, before any work, the parameters (``params`` over the signature's defaults) of a
    scene builder of :data:`SCENES` (given by name or as the function); other callables pass
    unchecked."""
    entry = scene_entry(scene)
    if entry is None or entry.check is None:
        return
    sig = inspect.signature(entry.builder)
    p = {k: v.default for k, v in sig.parameters.items() if v.default is not inspect.Parameter.empty}
    p.update(params)
    if p.get("network") is not None and getattr(p["network"], "radius", None) is not None:
        p["radius"] = p["network"].radius
    args = [p[k] for k in entry.check_args]
    probes = p.get("probes", 0)
    kw = {"margin": p.get("margin", 0.0), "probes": 1 if probes else 0}
    entry.check(*args, **kw)


def _scene_law(law, mu: float, law_params: dict, domain: tuple[float, float] | None = None):
    """The scene's spring law: ``law`` (default exp(mu x) - 1) with ``law_params``, on ``domain`` if given."""
    if law is None:
        if law_params:
            raise DomainError(f"unknown parameter(s) {', '.join(law_params)} for the default law exp(mu x) - 1 "
                              "(its parameter is mu)")
        law, law_params = "exponential", {"mu": mu}
    if domain is None:
        return as_law(law, **law_params)
    if isinstance(law, Law):
        raise DomainError("domain= applies to a law given by name or expression; a Law carries its own")
    return Law(law, domain=domain, **law_params)


#: a law whose odd part's slope never rises above f~'(0) by more than this does not stiffen
STIFFENING_TOLERANCE = 1e-9


def refuse_law_nsim_cannot_use(name: str, law: Law) -> None:
    """Refuse, before any long work, a law NSIM cannot read in scene ``name``: one that softens
    (every scene), or whose odd part is linear, so k_nl = f~' is constant (the scenes that calibrate
    NSIM: the calibration needs a range where the network stiffens). One line naming the scene."""
    try:
        curve = theory_reference(law, 1.0, points=40)
    except DomainError as exc:
        raise DomainError(f"scene {name!r}: {exc}") from None
    if REGISTRY[name].calibrates and float(curve.k_nl_pN_per_um.max()) <= 1.0 + STIFFENING_TOLERANCE:
        raise DomainError(f"scene {name!r}: NSIM does not apply to f(x) = {law.f}: its odd part is linear, so "
                          "k_nl = f~' is constant and no probe stiffens, and NSIM reads stress from stiffening "
                          "(k_lin > k0); the reference-curve scene measures such a network")


def run_scene(name: str, preset: str = "default", *, law=None, params: dict | None = None, seed: int = 0,
              cache_dir: str | Path | None = None, domain: tuple[float, float] | None = None,
              workers: int = 1) -> SceneRun:
    """Run one NSIM scene at a preset: build, relax, probe, infer, compare with the truth and
    the controls. ``law``: a Law, catalog name or expression (default exp(mu x) - 1), restricted
    to ``domain`` (lo, hi) when given (default: its natural domain);
    ``params`` override preset keys (others are the law's parameters); reference curves and
    calibrations are read from / written to ``cache_dir`` (keyed by law, parameters, seeds);
    ``workers`` > 1 computes the reference's realisations on a process pool (the fixed count
    gives the same numbers for any ``workers``; the adaptive rule adds them ``workers`` at a time)."""
    if name not in REGISTRY:
        raise DomainError(f"unknown scene {name!r}; scenes: {', '.join(REGISTRY)}")
    t0 = time.perf_counter()
    p, law_params = preset_params(name, preset, params)
    validate_params(p)
    if not (int(workers) == workers and workers >= 1):
        raise DomainError(f"workers must be an integer >= 1, got {workers!r}")
    check_seed(seed, DomainError)
    if law is not None and params and "mu" in params:     # an explicit mu belongs to the given law
        law_params = dict(law_params, mu=params["mu"])
    the_law = _scene_law(law, p.get("mu", 50.0), law_params, domain)
    refuse_law_nsim_cannot_use(name, the_law)
    timings: dict = {}
    success, message, results, arrays, scene = REGISTRY[name].runner(p, the_law, int(seed), cache_dir, timings,
                                                                     int(workers))
    p = dict(p, law=str(the_law.f), law_name=the_law.name)
    return SceneRun(name, preset, p, int(seed), bool(success), message, results, arrays,
                    time.perf_counter() - t0, timings, scene)
