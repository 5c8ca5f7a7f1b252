"""The NSIM runs of the scenes at a preset's parameters: each builds and relaxes its scene beside
its calibrations, infers the stress at the probes with NSIM and compares it with the truth, the
Lame solution and the linear-spring control.

A runner is called as ``runner(p, law, seed, cache_dir, timings, workers)`` (``p`` the preset's
parameters, ``timings`` filled in place) and returns ``(success, message, results, arrays,
scene_result)``; :func:`lattice.scenes.registry.run_scene` picks it by scene name.
"""

from __future__ import annotations

import math
import time

import numpy as np

from nsim_theory import as_law
from nsim_theory.errors import NsimError
from nsim_theory.jsonable import jsonable

from .._lib.progress import log
from ..measure import fcc_affine_stress, project_strain
from ..network import BodyEnergy, SpringEnergy, contracted_ball, ellipsoid_body, fcc_sphere
from ..nsim import (GEOMETRIES, binned_decay, calibrate_3d, infer_probes, lame_sphere, log_regression,
                    max_local_residual, nsim_metrics, strain_tensor, theory_reference, within_factor)
from .builders import ellipsoid_cell, homogeneous_prestrain_series, pinned_sphere
from .cache import ReferenceBeside, cached_macro, cached_reference, reference_rule, scene_calibrations
from .results import (SceneResult, calibration_dict, common_results, decay_fields, probe_arrays,
                      scene_timings, solver_dict)

__all__ = ["run_homogeneous_prestrain", "run_pinned_sphere", "run_ellipsoid_cell", "run_reference_curve",
           "run_macro_calibration"]


def _lame_decay(r, cell_radius, radius, contraction, k0, edges):
    lame = lame_sphere(cell_radius, radius, contraction, k0=k0)
    d = binned_decay(r, lame.sigma_rr(r), bins=edges, n_boot=0)
    out = d.to_dict()
    out["lame"] = lame.to_dict()
    return out


def _edges(r, bins=8):
    r = np.asarray(r, dtype=float)
    r = r[np.isfinite(r) & (r > 0)]
    if len(r) < 2:
        return np.array([1.0, 2.0])
    return np.geomspace(float(np.min(r)), float(np.max(r)) * (1 + 1e-9), bins + 1)


def run_homogeneous_prestrain(p: dict, law, seed: int, cache_dir, timings, workers: int = 1) -> tuple:
    with scene_calibrations(law, p, seed, cache_dir, timings, workers) as cals:
        t0 = time.perf_counter()
        series = homogeneous_prestrain_series(list(p["prestrains"]), radius=p["radius"], law=law,
                                              fiber_length=p["fiber_length"], seed=seed, probes=p["probes"],
                                              margin=p["margin"])
        timings["scene_s"] = round(time.perf_counter() - t0, 3)
        ref, mac, cal, cal_t = cals.result()
    ok_runs = [s for s in series if s.success]
    k = np.concatenate([s.k_lin for s in ok_runs]) if ok_runs else np.zeros(0)
    sig = np.concatenate([s.stress for s in ok_runs]) if ok_runs else np.zeros(0)
    r = np.concatenate([s.distance for s in ok_runs]) if ok_runs else np.zeros(0)
    strain = np.concatenate([np.full(len(s.k_lin), s.params["strain"]) for s in ok_runs]) if ok_runs else np.zeros(0)
    if not ok_runs:
        flags = sorted({f for s in series for f in s.flags})
        return (False, "; ".join(["no prestrain converged to a physical equilibrium", *flags]),
                {"solver": [solver_dict(s.solve) for s in series], "flags": flags}, {}, None)
    probes = infer_probes(r, k, sig, ref, cal, law=law, theory_calibration=cal_t)
    metrics = nsim_metrics(probes, decay=False)
    ok = (probes.flag == "ok") & (sig > 0)
    # SI Fig. 6d: proportionality at large stress -- the upper half of the true stresses carrying NSIM
    big = ok & (sig >= np.median(sig[ok])) if ok.any() else ok
    ratio = probes.sigma_nsim[big] / sig[big]
    pref = float(np.exp(np.mean(np.log(ratio)))) if big.sum() else math.nan
    pref_err = float(np.std(np.log(ratio), ddof=1) / math.sqrt(big.sum())) if big.sum() > 1 else math.nan
    reg_big = log_regression(sig[big], probes.sigma_nsim[big]).to_dict()
    loc = []
    for s in ok_runs:
        bnd_fixed = s.network.shell
        e = SpringEnergy(s.network, law)
        loc.append(max_local_residual(e, s.positions, bnd_fixed))
    res = common_results(ok_runs[-1], probes, metrics, ref, mac, cal, cal_t, float(max(loc)))
    res["solver"] = [solver_dict(s.solve) for s in series]
    res["scene_summary"] = [jsonable(s.summary()) for s in series]
    res["max_bond_force"] = float(max(s.solve.max_bond_force for s in ok_runs))
    res.update({"proportionality_prefactor": pref, "proportionality_prefactor_log_err": pref_err,
                "regression_large_stress": reg_big, "within_factor_2_large_stress":
                within_factor(probes.sigma_nsim[big], sig[big]).to_dict(),
                "prestrains_converged": int(len(ok_runs)), "prestrains": list(p["prestrains"])})
    for key in ("decay_exponent", "decay_exponent_ci", "decay_exponent_lame", "decay_exponent_power_plus_constant"):
        res[key] = None
    arrays = {f"probe_{k_}": v for k_, v in probes.arrays().items()}
    arrays["probe_strain"] = strain
    cover = _coverage_flag(probes.flag)
    res["flags"] = sorted({f for s in series for f in s.flags}) + ([cover] if cover else [])
    success = len(ok_runs) == len(series) and cal.success and not cover
    msg = "; ".join([f"{len(ok_runs)}/{len(series)} prestrains converged", *res["flags"],
                     f"a = {cal.a_Pa_per_pN:.3g}; NSIM/true at large stress {pref:.3g}"])
    return success, msg, res, arrays, ok_runs[-1]


def _linear_control(p: dict, law, timings: dict, run, decay_points, edges) -> tuple:
    """The same scene with linear springs of the law's k0 (``run(law)``), when the preset asks:
    ``(result or None, summary dict or None)``; its decay is fitted over ``edges`` on the points
    ``decay_points(result) -> (r, sigma)``."""
    if not p.get("linear_control"):
        return None, None
    t1 = time.perf_counter()
    log.info("linear-spring control: relaxing and probing")
    lin = run(as_law(f"{law.k0!r}*x"))
    timings["linear_control_s"] = round(time.perf_counter() - t1, 3)
    out = {"success": lin.success, "message": lin.message, "flags": list(lin.flags), "max_bond_strain":
           lin.max_bond_strain, "solver": solver_dict(lin.solve)}
    if lin.solve.success:       # a flagged control still gives its decay, with its flags beside it
        out["decay"] = binned_decay(*decay_points(lin), bins=edges).to_dict()
    return lin, out


#: a scene whose probes lie beyond the stiffest reference point in a larger fraction than this
#: cannot check NSIM (measured: the pinned sphere at cell strain 0.30 sent 45 % there, at 0.37
#: 90 %; docs/nsim3d.md)
MAX_BEYOND_REFERENCE = 0.5


def _coverage_flag(flags: np.ndarray) -> str | None:
    """Why the probes cannot check NSIM (most of them stiffer than the reference reaches), or None."""
    flags = np.asarray(flags).astype(str)
    beyond = int(np.sum(flags == "beyond_reference"))
    if len(flags) and beyond > MAX_BEYOND_REFERENCE * len(flags):
        return (f"NSIM has no answer at {beyond} of {len(flags)} probes (stiffer than the reference curve reaches): "
                f"the cell strains the network beyond the reference; shrink the cell or the contraction, or raise R")
    return None


def _cell_outcome(sc: SceneResult, cal, res: dict, arrays: dict, lin) -> tuple:
    """A cell scene's (success, message, results, arrays, scene): the linear control's stress and
    its probes' distances (reference and equilibrium frames) join the arrays; success needs the scene, the calibration and probes NSIM can answer."""
    if lin is not None and lin.solve.success:
        arrays["linear_stress"] = lin.stress
        arrays["linear_r"] = lin.distance
        body = getattr(lin, "body", None)       # the ellipsoid's centre moves with its rigid body
        center = np.zeros(3) if body is None else np.asarray(body.translation, dtype=float)
        arrays["linear_r_equilibrium"] = np.linalg.norm(np.asarray(lin.positions)[lin.probe_nodes] - center, axis=1)
    cover = _coverage_flag(arrays.get("probe_flag", ()))
    if cover:
        res["flags"] = list(res.get("flags", [])) + [cover]
    msg = "; ".join([sc.message, *([cover] if cover else []), f"a = {cal.a_Pa_per_pN:.3g} ({cal.status})"])
    return sc.success and cal.success and not cover, msg, res, arrays, sc


def run_pinned_sphere(p: dict, law, seed: int, cache_dir, timings, workers: int = 1) -> tuple:
    with scene_calibrations(law, p, seed, cache_dir, timings, workers) as cals:
        t0 = time.perf_counter()
        net = fcc_sphere(p["radius"], fiber_length=p["fiber_length"], seed=seed)
        kw = dict(cell_radius=p["cell_radius"], fiber_length=p["fiber_length"], seed=seed, probes=p["probes"],
                  margin=p["margin"], network=net, probe_spacing="log")
        log.info("cell scene R = %g (%d nodes): relaxing and probing", p["radius"], net.n_nodes)
        sc = pinned_sphere(p["radius"], p["contraction"], law=law, **kw)
        timings["scene_s"] = round(time.perf_counter() - t0, 3)
        timings.update(scene_timings(sc))
        edges = _edges(sc.distance)
        lin, lin_dict = _linear_control(p, law, timings, lambda k_law: pinned_sphere(
            p["radius"], p["contraction"], law=k_law, **kw), lambda r: (r.distance, r.stress), edges)
        ref, mac, cal, cal_t = cals.result()
    x = np.asarray(sc.positions)
    r_eq = np.linalg.norm(x[sc.probe_nodes], axis=1)
    probes = infer_probes(sc.distance, sc.k_lin, sc.stress, ref, cal, law=law, theory_calibration=cal_t)
    metrics = nsim_metrics(probes, r_eq=r_eq)
    lame = _lame_decay(sc.distance, p["cell_radius"], net.radius, p["contraction"], law.k0, edges)
    fixed = contracted_ball(net, p["cell_radius"], p["contraction"]).fixed
    loc = max_local_residual(SpringEnergy(net, law), x, fixed)
    res = common_results(sc, probes, metrics, ref, mac, cal, cal_t, loc)
    res.update(decay_fields(metrics, lame, None if lin_dict is None else lin_dict.get("decay")))
    res["lame"] = lame
    res["linear_control"] = lin_dict
    res["linear_control_flags"] = None if lin_dict is None else lin_dict["flags"]
    arrays = probe_arrays(sc, probes, r_eq)
    return _cell_outcome(sc, cal, res, arrays, lin)


def run_ellipsoid_cell(p: dict, law, seed: int, cache_dir, timings, workers: int = 1) -> tuple:
    with scene_calibrations(law, p, seed, cache_dir, timings, workers) as cals:
        t0 = time.perf_counter()
        net = fcc_sphere(p["radius"], fiber_length=p["fiber_length"], seed=seed)
        count = int(p["probes"])
        kw = dict(semi_axes=tuple(p["semi_axes"]), fiber_length=p["fiber_length"], seed=seed,
                  probes=count if count >= 0 else -1, margin=p["margin"], network=net, whole_plane=count < 0)
        log.info("cell scene R = %g (%d nodes): relaxing and probing", p["radius"], net.n_nodes)
        sc = ellipsoid_cell(p["radius"], p["contraction"], law=law, baseline=bool(p.get("baseline")), **kw)
        timings["scene_s"] = round(time.perf_counter() - t0, 3)
        timings.update(scene_timings(sc))
        # Fig. 3f: the decay along the contraction axis (the "along" cone, where the stress is tensile);
        # the whole plane mixes compressed (perpendicular) and stretched probes
        along = sc.probe_class == "along"
        if along.sum() < 6:
            along = np.ones(len(sc.probe_class), dtype=bool)
        edges = _edges(sc.distance[along])
        lin, lin_dict = _linear_control(p, law, timings, lambda k_law: ellipsoid_cell(
            p["radius"], p["contraction"], law=k_law, **kw), lambda r: (r.distance[along], r.stress[along]), edges)
        ref, mac, cal, cal_t = cals.result()
    x = np.asarray(sc.positions)
    center = sc.body.translation + np.zeros(3)
    r_eq = np.linalg.norm(x[sc.probe_nodes] - center, axis=1)
    probes = infer_probes(sc.distance, sc.k_lin, sc.stress, ref, cal, law=law, theory_calibration=cal_t)
    metrics = nsim_metrics(probes, decay=False)
    ok = probes.flag == "ok"
    metrics["decay_true"] = binned_decay(sc.distance[along], sc.stress[along], bins=edges).to_dict()
    metrics["decay_nsim"] = binned_decay(sc.distance[along & ok], probes.sigma_nsim[along & ok], bins=edges).to_dict()
    metrics["decay_true_equilibrium"] = binned_decay(r_eq[along], sc.stress[along],
                                                     bins=_edges(r_eq[along])).to_dict()
    metrics["decay_whole_plane"] = binned_decay(sc.distance, sc.stress, bins=_edges(sc.distance)).to_dict()
    metrics["decay_probes"] = "along the long axis past the tips (within 30 degrees of it, seen from the tip)" if along.sum() < len(along) else "all"
    # Lamé of the same clamped shell: the shape of A + B/r^3 over these bins depends only on R, K/G
    lame = _lame_decay(sc.distance[along], float(np.prod(p["semi_axes"]) ** (1 / 3)), net.radius,
                       p["contraction"] / 3.0, law.k0, edges)
    fixed = net.shell.copy()
    fixed[sc.body_index] = True
    be_inner = BodyEnergy(SpringEnergy(net, law), ellipsoid_body(net, p["semi_axes"],
                                                                  contraction=p["contraction"])).inner
    loc = max_local_residual(be_inner, x, fixed)
    res = common_results(sc, probes, metrics, ref, mac, cal, cal_t, loc)
    res.update(decay_fields(metrics, lame, None if lin_dict is None else lin_dict.get("decay")))
    res["decay_exponent_whole_plane"] = metrics["decay_whole_plane"]["p"]
    res["lame"] = lame
    res["linear_control"] = lin_dict
    res["linear_control_flags"] = None if lin_dict is None else lin_dict["flags"]
    # Fig. 3c: stiffening k_lin / k0 at the probes nearest the cell, along and across its axis
    for name, key in (("along", "stiffening_parallel"), ("perpendicular", "stiffening_perpendicular")):
        sel = np.nonzero((sc.probe_class == name) & np.isfinite(sc.k_lin))[0]
        near = sel[np.argsort(sc.distance[sel])[:3]]
        res[key] = float(np.median(sc.k_lin[near]) / ref.k0) if len(near) else None
        if sc.k_lin_baseline is not None and len(near):
            res[key + "_control"] = float(np.median(sc.k_lin_baseline[near]) / ref.k0)
        res[key + "_distance"] = [float(v) for v in sc.distance[near]]
        dec = binned_decay(sc.distance[sel], sc.stress[sel], bins=6, n_boot=200).to_dict() if len(sel) >= 6 else None
        res[f"decay_{name}"] = dec
    b = sc.body
    res.update({"body_force_residual": b.relative_force, "body_torque_residual": b.relative_torque})
    arrays = probe_arrays(sc, probes, r_eq)
    arrays["probe_class"] = sc.probe_class
    if sc.k_lin_baseline is not None:
        arrays["probe_k_lin_baseline"] = sc.k_lin_baseline
    return _cell_outcome(sc, cal, res, arrays, lin)


def run_reference_curve(p: dict, law, seed: int, cache_dir, timings, workers: int = 1) -> tuple:
    seeds = tuple(range(1000, 1000 + int(p["realisations"])))
    ref = cached_reference(law, p["radius"], p["fiber_length"], seeds, cache_dir, timings, workers,
                            rule=reference_rule(p), boundary=p.get("boundary", "clamped"))
    th = theory_reference(law, ref.k0)
    res = {"reference": ref.to_dict(), "k0": ref.k0, "k0_err": ref.k0_err, "k0_spread": ref.k0_spread,
           "forces_reached_by_all": int(np.sum(ref.n_curves == len(ref.seeds))),
           "realisations_used": len(ref.seeds), "realisations_per_force": ref.n_curves.tolist(),
           "max_log_sem": float(np.nanmax(ref.log_sem)) if np.isfinite(ref.log_sem).any() else None,
           "max_log_spread": float(np.nanmax(ref.log_spread)) if np.isfinite(ref.log_spread).any() else None}
    arrays = {f"reference_{k}": v for k, v in ref.arrays().items()}
    arrays["theory_force"], arrays["theory_k_nl"] = th.force_pN, th.k_nl_pN_per_um
    return ref.success, ref.message, res, arrays, None


def run_macro_calibration(p: dict, law, seed: int, cache_dir, timings, workers: int = 1) -> tuple:
    res, arrays, ok = {"geometries": {}}, {}, True
    seeds = tuple(range(1000, 1000 + int(p["realisations"])))        # >= 2: validate_params
    with ReferenceBeside(law, p.get("reference_radius", 12.0), p["fiber_length"], seeds, cache_dir, timings,
                         workers, reference_rule(p)) as pending:
        macs = {geo: cached_macro(law, p["box"], p["fiber_length"], p["strains"], geo, seed, cache_dir, timings,
                                   key=f"macro_{geo}") for geo in GEOMETRIES}
        ref = pending.result()
    for geo, mac in macs.items():
        d = mac.to_dict()
        aff = np.array([project_strain(fcc_affine_stress(law, np.eye(3) + strain_tensor(geo, g)),
                                       strain_tensor(geo)) for g in mac.strains])
        d["affine_undiluted_stress"] = aff.tolist()
        d["calibration"] = calibration_dict(calibrate_3d(ref, mac))
        res["geometries"][geo] = d
        ok &= mac.success
        arrays[f"{geo}_strain"], arrays[f"{geo}_stress"] = mac.strains, mac.stress
        arrays[f"{geo}_affine"] = aff
        try:
            m = mac.to_macro_curve()
            arrays[f"{geo}_K"], arrays[f"{geo}_K_stress"] = m.K_Pa, m.stress_Pa
        except NsimError:
            pass
    res["calibration_a"] = {g: res["geometries"][g]["calibration"]["a"] for g in GEOMETRIES}
    arrays["reference_forces"], arrays["reference_k_nl"] = ref.forces, ref.k_nl
    arrays["reference_k0"] = np.array([ref.k0])
    res["K0"] = {g: res["geometries"][g].get("K0") for g in GEOMETRIES}
    return ok, "; ".join(res["geometries"][g]["message"] for g in GEOMETRIES), res, arrays, None
