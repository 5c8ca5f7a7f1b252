"""The calibration box of SI §3.4 and the factor a of Eq. 1.

:func:`macro_rheology` strains a periodic network (isotropic dilation, uniaxial, volume-conserving
uniaxial; :data:`GEOMETRIES`, :func:`strain_tensor`), relaxes it at every strain and takes the stress
by the mean stress theorem; :meth:`MacroRheology.to_macro_curve` gives K(σ). :func:`calibrate_3d`
finds a by :func:`nsim_theory.inference.calibrate` (the very function used on measured data), for
the experimentalist's reference and for the spring law's own k_nl(F) (the theory's route).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from nsim_theory import Law, as_law
from nsim_theory.errors import DomainError, NsimError
from nsim_theory.inference import Calibration, MacroCurve, ReferenceCurve, calibrate, macro_modulus

from .._lib.progress import log
from ..measure import macroscopic_stress, project_strain
from ..network import Network, SpringEnergy, axis_frame, deform_box, fcc_box, one_pinned_node
from ..solve import minimize
from .metrics import max_local_residual
from .records import json_floats
from .reference import Reference3D

__all__ = ["MacroRheology", "macro_rheology", "GEOMETRIES", "strain_tensor", "calibrate_3d"]


#: SI §3.4 strain geometries (unit strain tensors; the uniaxial ones along (111), like the probes)
GEOMETRIES = ("isotropic", "uniaxial", "volume-conserving")


def strain_tensor(geometry: str, gamma: float = 1.0, axis=(1.0, 1.0, 1.0)) -> np.ndarray:
    """The strain matrix γ ê_γ of SI §3.4 for ``geometry``."""
    q = axis_frame(axis)
    if geometry == "isotropic":
        d = np.eye(3)
    elif geometry == "uniaxial":
        d = q @ np.diag([1.0, 0.0, 0.0]) @ q.T
    elif geometry == "volume-conserving":
        d = q @ np.diag([1.0, -0.5, -0.5]) @ q.T
    else:
        raise DomainError(f"geometry must be one of {', '.join(GEOMETRIES)}, got {geometry!r}")
    return gamma * d


@dataclass(frozen=True, repr=False)
class MacroRheology:
    """A periodic box strained step by step: scalar stress σ = Tr(γ̂·σ̂)/‖γ̂‖ (SI §3.4) at
    each strain reached, the full tensors, and the solver outcome per step."""

    geometry: str
    strains: np.ndarray
    stress: np.ndarray               # scalar stress per strain (NaN where not converged)
    stress_tensors: np.ndarray       # (n, 3, 3)
    converged: np.ndarray
    max_relative_residual: float
    max_local_residual: float
    nodes: int
    bonds: int
    params: dict
    wall_s: float
    failures: tuple[str, ...] = ()   # "gamma = G: the minimiser's message" per step not relaxed

    @property
    def success(self) -> bool:
        return bool(self.converged.all())

    @property
    def message(self) -> str:
        text = (f"{self.geometry}: {int(self.converged.sum())} of {len(self.strains)} strains relaxed "
                f"({self.nodes} nodes)")
        return text + "".join(f"; not relaxed at {f}" for f in self.failures)

    def to_macro_curve(self) -> MacroCurve:
        """K = dσ/dγ by the log-log smoothing spline of :func:`nsim_theory.inference.macro_modulus`."""
        ok = self.converged & (self.stress > 0)
        return macro_modulus(self.strains[ok], self.stress[ok])

    def to_dict(self) -> dict:
        out = {"geometry": self.geometry, "success": self.success, "message": self.message,
               "nodes": self.nodes, "bonds": self.bonds, "max_relative_residual": self.max_relative_residual,
               "max_local_residual": self.max_local_residual, "params": dict(self.params),
               "strains": self.strains.tolist(), "stress": json_floats(self.stress), "wall_s": round(self.wall_s, 3),
               "failures": list(self.failures)}
        try:
            m = self.to_macro_curve()
            out.update({"K0": m.K0_Pa, "K0_err": m.K0_err_Pa, "K": json_floats(m.K_Pa)})
        except NsimError as exc:
            out["K_error"] = str(exc)
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        return {"strains": self.strains, "stress": self.stress, "stress_tensors": self.stress_tensors,
                "converged": self.converged}

    @classmethod
    def from_arrays(cls, arrays, summary: dict) -> "MacroRheology":
        return cls(summary["geometry"], np.asarray(arrays["strains"]), np.asarray(arrays["stress"]),
                   np.asarray(arrays["stress_tensors"]), np.asarray(arrays["converged"], dtype=bool),
                   summary["max_relative_residual"], summary["max_local_residual"], summary["nodes"],
                   summary["bonds"], summary["params"], summary["wall_s"], tuple(summary.get("failures", ())))

    def __repr__(self) -> str:
        return f"MacroRheology({self.message})"


def macro_rheology(law: Law | str, n: int, geometry: str = "isotropic", *, strains=None,
                   fiber_length: int | None = 10, seed: int = 0, rtol: float = 1e-8,
                   network: Network | None = None, **law_params: float) -> MacroRheology:
    """SI §3.4: an ``n``³-cell periodic box under ``geometry`` strain (default γ from 1e-5 to
    0.46 in 30 log steps), the box deformed Lees-Edwards style (:func:`deform_box`), relaxed
    at every step from the previous equilibrium mapped affinely, stress by the mean stress
    theorem (:func:`lattice.measure.macroscopic_stress`, Cauchy, current volume). One node is
    pinned (translations). A step that fails to converge is recorded and the ramp goes on."""
    t0 = time.perf_counter()
    law = as_law(law, **law_params)
    g = np.geomspace(1e-5, 0.46, 30) if strains is None else np.asarray(strains, dtype=float)
    if g.ndim != 1 or len(g) < 2 or not np.all(np.diff(g) > 0) or not g[0] > 0:
        raise DomainError("strains must be increasing positive values")
    unit = strain_tensor(geometry)
    net = network if network is not None else fcc_box(n, fiber_length=fiber_length, seed=seed)
    fixed = one_pinned_node(net)
    sig = np.full(len(g), np.nan)
    tens = np.full((len(g), 3, 3), np.nan)
    conv = np.zeros(len(g), dtype=bool)
    x_prev, f_prev = np.array(net.positions), np.eye(3)
    worst_rel, worst_loc, failures = 0.0, 0.0, []
    prec = None         # one AMG hierarchy reused up the strains (not rebuilt at each), refreshed when CG slows
    for i, gamma in enumerate(g):
        f = np.eye(3) + gamma * unit
        energy = SpringEnergy(net, law, box=deform_box(net, f))
        x0 = (x_prev @ np.linalg.inv(f_prev).T) @ f.T
        res = minimize(energy, x0, fixed, rtol=rtol, preconditioner=prec, amg_refresh="on-growth")
        prec = res.preconditioner if res.success else None
        log.info("macro box %d^3 %s: strain %d of %d (gamma = %.3g) %s, %.0f s", n, geometry, i + 1, len(g),
                 gamma, "relaxed" if res.success else "NOT relaxed", time.perf_counter() - t0)
        if not res.success:
            failures.append(f"gamma = {gamma:.3g}: {res.message}")
            continue
        conv[i] = True
        x_prev, f_prev = np.array(res.positions), f
        tens[i] = macroscopic_stress(energy, res.positions)
        sig[i] = project_strain(tens[i], unit)
        worst_rel = max(worst_rel, res.relative_residual)
        worst_loc = max(worst_loc, max_local_residual(energy, res.positions, fixed))
    params = {"law": str(law.f), "n": int(n), "fiber_length": fiber_length, "seed": int(seed), "rtol": rtol,
              "geometry": geometry}
    return MacroRheology(geometry, g, sig, tens, conv, worst_rel, worst_loc, net.n_nodes, net.n_bonds, params,
                         time.perf_counter() - t0, tuple(failures))


def calibrate_3d(reference: Reference3D | ReferenceCurve, macro: MacroRheology | MacroCurve,
                 **options) -> Calibration:
    """The factor a of Eq. 1 (σ = a F_eff) by :func:`nsim_theory.inference.calibrate`:
    the same code as for measured data (units: lattice stress per lattice force)."""
    ref = reference.to_reference() if isinstance(reference, Reference3D) else reference
    mac = macro.to_macro_curve() if isinstance(macro, MacroRheology) else macro
    return calibrate(ref, mac, **options)
