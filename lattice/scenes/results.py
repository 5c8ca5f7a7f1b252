"""What a scene returns: :class:`SceneResult` (one relaxed and probed network),
:class:`BodySceneResult` (with a rigid cell), :class:`SceneRun` (one ``nsim scene run``), and the
helpers that turn them, their solves and their calibrations into the run's JSON-able results.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

import nsim_theory
from nsim_theory.jsonable import jsonable

from ..network import Network
from ..solve import BodyResult, ContinuationResult, MinimizeResult

__all__ = ["SceneResult", "BodySceneResult", "SceneRun", "calibration_dict", "solver_dict", "scene_timings",
           "common_results", "probe_arrays", "decay_fields"]


@dataclass(frozen=True, repr=False)
class SceneResult:
    """One scene run: parameters, network, minimisation and probe measurements."""

    scene: str
    params: dict
    network: Network
    solve: MinimizeResult | ContinuationResult
    positions: np.ndarray
    probe_nodes: np.ndarray
    probe_directions: np.ndarray
    k_lin: np.ndarray               # linear stiffness at each probe (NaN if not measured)
    stress: np.ndarray              # local stress projected on the probe direction
    distance: np.ndarray            # distance of each probe node from the centre (reference)
    wall_s: float
    timings: dict = field(default_factory=dict)
    #: why the relaxed network is not physical (:func:`lattice.scenes.physical_flags`); empty if it is
    flags: tuple = ()
    #: largest bond strain l/l0 - 1 over bonds with a free end
    max_bond_strain: float = math.nan

    @property
    def success(self) -> bool:
        """The solver converged and the result is physical (no :attr:`flags`)."""
        return bool(self.solve.success) and not self.flags

    @property
    def message(self) -> str:
        """The solver's message, with the flags that refuse success."""
        return "; ".join((self.solve.message, *self.flags))

    def summary(self) -> dict:
        """The JSON object of ``nsim scene run --json``."""
        s = self.solve.summary()
        res = self.solve.result if isinstance(self.solve, ContinuationResult) else self.solve
        out = {"scene": self.scene, "params": self.params, "nodes": self.network.n_nodes,
               "bonds": self.network.n_bonds, "wall_s": round(self.wall_s, 3),
               "success": self.success, "status": s["status"], "message": self.message,
               "solver_success": s["success"], "flags": list(self.flags), "max_bond_strain": self.max_bond_strain,
               "iterations": s["iterations"], "energy": s["energy"], "max_residual": res.max_residual,
               "max_bond_force": res.max_bond_force, "relative_residual": res.relative_residual,
               "max_local_residual": res.max_local_residual,
               "cg_iterations": s.get("cg_iterations"), "network": self.network.summary(),
               "timings": {**self.timings, "peak_memory_mb": res.peak_memory_mb}, "solver_timings": res.timings,
               "probes": int(len(self.probe_nodes))}
        if isinstance(self.solve, ContinuationResult):
            out["load_steps"] = list(self.solve.loads)
            out["failed_loads"] = list(self.solve.failed_loads)
        if len(self.probe_nodes):
            ok = np.isfinite(self.k_lin)
            out["k_lin"] = {"min": float(np.min(self.k_lin[ok])) if ok.any() else None,
                            "median": float(np.median(self.k_lin[ok])) if ok.any() else None,
                            "max": float(np.max(self.k_lin[ok])) if ok.any() else None}
            out["stress"] = {"min": float(self.stress.min()), "median": float(np.median(self.stress)),
                             "max": float(self.stress.max())}
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """Arrays to save (``np.savez``)."""
        return {"positions": np.asarray(self.positions), "reference": self.network.positions,
                "bonds": self.network.bonds, "probe_nodes": self.probe_nodes,
                "probe_directions": self.probe_directions, "k_lin": self.k_lin, "stress": self.stress,
                "distance": self.distance}

    def __repr__(self) -> str:
        return (f"SceneResult(scene={self.scene!r}, success={self.success}, nodes={self.network.n_nodes}, "
                f"probes={len(self.probe_nodes)}, wall_s={self.wall_s:.2f})")


@dataclass(frozen=True, repr=False)
class BodySceneResult(SceneResult):
    """A scene with a rigid body: adds the body's balance and the probes' classes."""

    body: BodyResult | None = None
    probe_class: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U13"))
    k_lin_baseline: np.ndarray | None = None   # k_lin at the same probes with no contraction
    body_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def summary(self) -> dict:
        out = super().summary()
        b = self.body
        out.update({"net_force": [float(v) for v in b.net_force], "net_torque": [float(v) for v in b.net_torque],
                    "body_nodes": b.body_nodes, "total_force": b.total_force, "total_torque": b.total_torque,
                    "relative_force": b.relative_force, "relative_torque": b.relative_torque,
                    "body_translation": [float(v) for v in b.translation],
                    "body_rotation_rad": float(np.linalg.norm(b.rotation))})
        groups = {}
        for name in ("along", "perpendicular"):
            sel = (self.probe_class == name) & np.isfinite(self.k_lin)
            if sel.any():
                groups[name] = {"n": int(sel.sum()), "median": float(np.median(self.k_lin[sel])),
                                "min": float(self.k_lin[sel].min()), "max": float(self.k_lin[sel].max())}
                if self.k_lin_baseline is not None:
                    groups[name]["baseline_median"] = float(np.median(self.k_lin_baseline[sel]))
        if groups:
            out["k_lin_by_direction"] = groups
            out["probe_table"] = [
                {"node": int(n), "class": str(c), "distance": round(float(d), 4), "k_lin": float(k),
                 **({"k_lin_baseline": float(kb)} if self.k_lin_baseline is not None else {})}
                for n, c, d, k, kb in zip(self.probe_nodes, self.probe_class, self.distance, self.k_lin,
                                          self.k_lin_baseline if self.k_lin_baseline is not None
                                          else np.full(len(self.k_lin), np.nan))]
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        out = super().arrays()
        out["body_nodes"] = np.asarray(self.body_index)
        out["probe_class"] = np.asarray(self.probe_class)
        if self.k_lin_baseline is not None:
            out["k_lin_baseline"] = self.k_lin_baseline
        return out


@dataclass(frozen=True, repr=False)
class SceneRun:
    """One ``nsim scene run``: the scene's parameters, every number it measured (with its
    uncertainty, nested in ``results``), the arrays behind the figures, and timings.
    :meth:`to_dict` is the JSON-able summary; :meth:`scalars` its flat scalar part (for sweeps)."""

    scene: str
    preset: str
    params: dict
    seed: int
    success: bool
    message: str
    results: dict
    arrays: dict = field(default_factory=dict)
    wall_s: float = 0.0
    timings: dict = field(default_factory=dict)
    #: the relaxed scene (a SceneResult; the last prestrain of a series) for VTK export, or None
    scene_result: object = field(default=None, repr=False, compare=False)

    def to_dict(self) -> dict:
        return {"scene": self.scene, "preset": self.preset, "seed": self.seed, "params": jsonable(self.params),
                "library_version": nsim_theory.__version__, "success": self.success, "message": self.message,
                **jsonable(self.results), "wall_s": round(self.wall_s, 3), "timings": dict(self.timings)}

    def scalars(self) -> dict:
        """The top-level numbers and flags of :meth:`to_dict` (no lists or nested objects)."""
        return {k: v for k, v in self.to_dict().items() if isinstance(v, (int, float, str, bool)) or v is None}

    def __repr__(self) -> str:
        return f"SceneRun(scene={self.scene!r}, preset={self.preset!r}, success={self.success}, wall_s={self.wall_s:.1f})"


def calibration_dict(c) -> dict:
    """A calibration (:func:`lattice.nsim.calibrate_3d`) as the run's JSON object."""
    return {"success": c.success, "message": c.message, "a": c.a_Pa_per_pN, "a_err": c.a_err_Pa_per_pN,
            "ln_a_err": c.ln_a_err, "stiffening_range": list(c.stiffening_range),
            "exponent_macro": c.exponent_macro, "exponent_micro": c.exponent_micro}


def solver_dict(solve) -> dict:
    """A minimisation or continuation's summary with its residuals, without its timings."""
    res = solve.result if isinstance(solve, ContinuationResult) else solve
    out = solve.summary()
    out.pop("timings", None)
    out.update({"max_residual": res.max_residual, "max_bond_force": res.max_bond_force,
                "relative_residual": res.relative_residual})
    return jsonable(out)


def scene_timings(sc: SceneResult) -> dict:
    """The scene's own phases (build, minimisation, probes) lifted into the run's timings, so
    ``--json`` shows ``timings.minimize_s`` beside ``timings.probes_s``."""
    keep = ("build_s", "minimize_s", "probes_s", "baseline_probes_s", "probes_failed", "probes_method",
            "probes_fallback")
    return {k: v for k, v in sc.timings.items() if k in keep}


def common_results(scene_res: SceneResult, probes, metrics, ref, mac, cal, cal_t, local_residual) -> dict:
    """The results every probed scene reports: network, solve, NSIM's metrics, calibrations,
    reference and macro box."""
    res = scene_res.solve.result if isinstance(scene_res.solve, ContinuationResult) else scene_res.solve
    reg = metrics["regression"]
    s = scene_res.summary()
    return {
        "nodes": s["nodes"], "bonds": s["bonds"], "iterations": s["iterations"], "energy": s["energy"],
        "max_residual": s["max_residual"], "status": s["status"],
        "success_solver": bool(scene_res.solve.success), "flags": list(scene_res.flags),
        "max_bond_strain": scene_res.max_bond_strain, "max_local_residual": local_residual,
        "max_bond_force": res.max_bond_force, "relative_residual": res.relative_residual,
        "regression_exponent": reg["exponent"], "regression_exponent_err": reg["exponent_err"],
        "regression_prefactor": reg["prefactor"], "regression_prefactor_log_err": reg["prefactor_log_err"],
        "regression_true_on_nsim_exponent": metrics["regression_true_on_nsim"]["exponent"],
        "regression_true_on_nsim_prefactor": metrics["regression_true_on_nsim"]["prefactor"],
        "rho_klin_r": metrics["rho_klin_r"]["rho"], "rho_sigma_r": metrics["rho_sigma_r"]["rho"],
        "rho_klin_sigma": metrics["rho_klin_sigma"]["rho"],
        "within_factor_2": metrics["within_factor_2"]["value"],
        "calibration_a": cal.a_Pa_per_pN, "calibration_a_err": cal.a_err_Pa_per_pN,
        "calibration_a_theory": cal_t.a_Pa_per_pN, "outside_nsim": metrics["outside_nsim"],
        "probes": metrics["probes"], "k0": ref.k0, "k0_err": ref.k0_err,
        "metrics": metrics, "calibration": calibration_dict(cal), "calibration_theory": calibration_dict(cal_t),
        "reference": ref.to_dict(), "macro": mac.to_dict(), "solver": solver_dict(scene_res.solve),
        "scene_summary": jsonable(scene_res.summary()),
    }


def probe_arrays(scene_res, probes, r_eq) -> dict:
    """The probes' arrays of a run (``probe_*``): NSIM's inference and where the probes are."""
    out = {f"probe_{k}": v for k, v in probes.arrays().items()}
    out.update({"probe_nodes": scene_res.probe_nodes, "probe_r_equilibrium": r_eq,
                "probe_positions": np.asarray(scene_res.positions)[scene_res.probe_nodes],
                "probe_reference_positions": scene_res.network.positions[scene_res.probe_nodes]})
    return out


def decay_fields(metrics, lame_decay, linear_decay) -> dict:
    """The decay exponents of a cell scene (true, NSIM's, Lame's, the linear control's) as result keys."""
    d = metrics["decay_true"]
    return {"decay_exponent": d["p"], "decay_exponent_ci": d["p_ci"],
            "decay_exponent_power_plus_constant": d["p_power_plus_constant"],
            "decay_exponent_power_plus_constant_ci": d["p_power_plus_constant_ci"],
            "decay_exponent_nsim": metrics["decay_nsim"]["p"], "decay_exponent_nsim_ci": metrics["decay_nsim"]["p_ci"],
            "decay_exponent_equilibrium_frame": metrics.get("decay_true_equilibrium", {}).get("p"),
            "decay_exponent_lame": lame_decay["p"],
            "decay_exponent_lame_power_plus_constant": lame_decay["p_power_plus_constant"],
            "decay_exponent_linear_control": None if linear_decay is None else linear_decay["p"],
            "decay_exponent_linear_control_ci": None if linear_decay is None else linear_decay["p_ci"],
            "frame": "reference positions for r (equilibrium-frame exponent beside it); stress projected on the "
                     "probe direction towards the centre in the equilibrium configuration"}
