"""Main-text Fig. 3: the rigid ellipsoidal cell contracted along (111), probed in the plane that
holds its long axis (the ``ellipsoid-cell`` scene). Probes are classed by the scene: ``along``
(past the tips, within 30° of the axis seen from the tip: the paper's "along the contraction
direction"), ``perpendicular`` (beside the flanks) and ``oblique``.
"""

from __future__ import annotations

import math

import numpy as np

from .core import Check, Outcome, at_least, over_seeds, records_of, scene_claim, within
from .measures import (DECAY_BOOT, NONLINEAR_RATIO, decay_of, edges_of, fraction_within, lame_decay, probes_of,
                       seed_estimate, stiffening_near)

__all__: list[str] = []

_SCENE = ("ellipsoid-cell",)


def _along_nonlinear(p) -> np.ndarray:
    return (p.cls == "along") & p.ok & (p.ratio >= NONLINEAR_RATIO)


@scene_claim("fig3b.reference_stiffens", "main text, Fig. 3b; SI §2",
             "the remote network stiffens with the probe force by orders of magnitude",
             "k_nl rises from k0 by ~10²-10³ over F = 10^-2 ... 10^5", ("reference-curve",),
             "the reference curve (its realisations' seeds are fixed, so one record holds them all): log10 of "
             "the realisations' geometric-mean k_nl at the largest force they reached over k0, with the "
             "standard error of ln k_nl there; 'orders of magnitude' read as at least 2")
def _reference_stiffens(records: dict) -> Outcome:
    rec = records_of(records, "reference-curve")[0]
    k, sem = rec.arrays["reference_k_nl"], rec.arrays["reference_log_sem"]
    last = int(np.nonzero(np.isfinite(k))[0][-1])
    span = float(np.log10(k[last] / rec.summary["k0"]))
    half = 1.96 * float(sem[last]) / math.log(10) if np.isfinite(sem[last]) else math.nan
    force = float(rec.arrays["reference_forces"][last])
    est = over_seeds([span], [rec.seed], own_interval=(span - half, span + half))
    checks = (at_least(est, 2.0, "log10 k_nl(F_max)/k0"),)
    return Outcome(est, checks, f"log10 of k_nl's rise over k0 at F = {force:.3g}: {est.text()} "
                                f"({int(rec.arrays['reference_n_curves'][last])} realisations reached it)",
                   corrected=f"k_nl rises by 10^{est.text()}")


@scene_claim("fig3c.along_vs_across", "main text, Fig. 3c",
             "k_lin near the cell is much larger along the contraction direction than perpendicular to it",
             "along: up to ~10² k0 near the cell; perpendicular: ~k0", _SCENE,
             "the 3 probes of each class nearest the cell (median k_lin/k0): the paper's red and yellow "
             "symbols at the smallest r; 'much larger' read as at least 10x; the ratios of the seeds are "
             "averaged as logs (a geometric mean: they differ by factors)")
def _along_vs_across(records: dict) -> Outcome:
    recs = records_of(records, "ellipsoid-cell")

    def ratio(rec):
        p = probes_of(rec)
        return stiffening_near(p, "along") / stiffening_near(p, "perpendicular")

    est = seed_estimate(recs, ratio, log=True)
    along = seed_estimate(recs, lambda r: stiffening_near(probes_of(r), "along"), log=True)
    across = seed_estimate(recs, lambda r: stiffening_near(probes_of(r), "perpendicular"), log=True)
    controls = {}
    if all(r.arrays.get("probe_k_lin_baseline") is not None for r in recs):
        controls["non-contracting cell, along/across"] = seed_estimate(recs, lambda r: stiffening_near(
            probes_of(r), "along", probes_of(r).k_lin_baseline) / stiffening_near(
            probes_of(r), "perpendicular", probes_of(r).k_lin_baseline), log=True)
    checks = (at_least(est, 10.0, "k_lin along / across nearest the cell"),)
    return Outcome(est, checks, f"along {along.text()} k0, across {across.text()} k0; ratio {est.text()}",
                   corrected=f"k_lin along / across = {est.text()} (not 10x)", controls=controls,
                   beside={"along k_lin/k0": along, "across k_lin/k0": across})


@scene_claim("fig3c.noncontracting", "main text, Fig. 3c",
             "with a non-contracting rigid cell the stiffening vanishes: k_lin ≈ k0 near the cell",
             "blue symbols at ~k0", _SCENE,
             "the same 3 along probes nearest the cell, k_lin of the scene with no contraction; "
             "'≈ k0' read as within a factor 2")
def _noncontracting(records: dict) -> Outcome:
    recs = records_of(records, "ellipsoid-cell")
    if any(r.arrays.get("probe_k_lin_baseline") is None for r in recs):
        return Outcome(None, evidence="the records carry no non-contracting control (baseline=False)")
    est = seed_estimate(recs, lambda r: stiffening_near(probes_of(r), "along", probes_of(r).k_lin_baseline))
    contracting = seed_estimate(recs, lambda r: stiffening_near(probes_of(r), "along"))
    checks = (within(est, 0.5, 2.0, "non-contracting k_lin/k0 along, nearest the cell"),)
    return Outcome(est, checks, f"non-contracting {est.text()} k0 against contracting {contracting.text()} k0",
                   corrected=f"non-contracting k_lin/k0 = {est.text()}",
                   controls={"contracting cell": contracting})


@scene_claim("fig3d.compressed_perpendicular", "main text, Fig. 3d",
             "the points NSIM cannot use (k_lin < k0, soft compressed regions) lie perpendicular to the axis",
             "absent points along the perpendicular direction", _SCENE,
             "the fraction of probes flagged below_k0 in the perpendicular class against the along class")
def _compressed_perpendicular(records: dict) -> Outcome:
    recs = records_of(records, "ellipsoid-cell")

    def share(cls):
        def per(rec):
            p = probes_of(rec)
            m = p.cls == cls
            return float(np.mean(p.flag[m] == "below_k0")) if m.any() else math.nan
        return per

    perp = seed_estimate(recs, share("perpendicular"))
    along = seed_estimate(recs, share("along"))
    diff = seed_estimate(recs, lambda r: share("perpendicular")(r) - share("along")(r))
    checks = (at_least(diff, 0.1, "below_k0 share perpendicular minus along"),)
    return Outcome(perp, checks, f"below k0: perpendicular {perp.text()}, along {along.text()}",
                   corrected=f"below-k0 share perpendicular minus along = {diff.text()}",
                   beside={"along": along, "perpendicular minus along": diff})


@scene_claim("fig3e", "main text, Fig. 3e",
             "NSIM infers the stress within a factor of 2 in the nonlinear regime",
             "within a factor 2 (the probes of Fig. 3b, along the contraction direction)", _SCENE,
             f"like for like with panel b: along-class probes that NSIM answers (flag ok) in the nonlinear "
             f"regime k_lin >= {NONLINEAR_RATIO:g} k0; 'within a factor 2' read as at least 90 % of them")
def _fig3e(records: dict) -> Outcome:
    recs = records_of(records, "ellipsoid-cell")

    def frac(sel):
        def per(rec):
            p = probes_of(rec)
            m = sel(p)
            return fraction_within(p.sigma_nsim[m], p.sigma_true[m], 2.0)[0]
        return per

    def own(sel):
        def one(rec):
            p = probes_of(rec)
            m = sel(p)
            return fraction_within(p.sigma_nsim[m], p.sigma_true[m], 2.0)[1]
        return one

    est = seed_estimate(recs, frac(_along_nonlinear), interval_of_one=own(_along_nonlinear))
    plane = seed_estimate(recs, frac(lambda p: p.ok), interval_of_one=own(lambda p: p.ok))
    theory = seed_estimate(recs, lambda r: fraction_within(probes_of(r).sigma_theory[_along_nonlinear(probes_of(r))],
                                                           probes_of(r).sigma_true[_along_nonlinear(probes_of(r))],
                                                           2.0)[0])

    def constant(rec):      # a trivial estimator: the median true stress of the selection, everywhere
        p = probes_of(rec)
        m = _along_nonlinear(p)
        guess = np.full(int(m.sum()), np.median(p.sigma_true[m])) if m.any() else np.zeros(0)
        return fraction_within(guess, p.sigma_true[m], 2.0)[0]

    n = [int(_along_nonlinear(probes_of(r)).sum()) for r in recs]
    checks = (at_least(est, 0.9, "fraction within x2, along, k_lin >= 2 k0"),)
    return Outcome(est, checks, f"{est.text()} of {min(n)}-{max(n)} probes per seed (the whole plane's ok "
                                f"probes: {plane.text()})",
                   corrected=f"within x2 at a fraction {est.text()} of the along probes in the nonlinear regime",
                   controls={"constant estimator (median true stress)": seed_estimate(recs, constant)},
                   beside={"whole plane, ok probes": plane, "theory route (law's exact F_eff)": theory})


def _decays(rec, n_boot: int) -> dict:
    p = probes_of(rec)
    along = p.cls == "along"
    edges = edges_of(p.r[along])
    out = {"true": decay_of(p.r[along], p.sigma_true[along], edges, rec.seed, n_boot),
           "nsim": decay_of(p.r[along & p.ok], p.sigma_nsim[along & p.ok], edges, rec.seed, n_boot),
           "true_equilibrium": decay_of(p.r_eq[along], p.sigma_true[along], edges_of(p.r_eq[along]), rec.seed,
                                        n_boot),
           "nsim_equilibrium": decay_of(p.r_eq[along & p.ok], p.sigma_nsim[along & p.ok], edges_of(p.r_eq[along]),
                                        rec.seed, n_boot)}
    if p.linear_stress is not None:
        out["linear"] = decay_of(p.r[along], p.linear_stress[along], edges, rec.seed, n_boot)
    if p.linear_r_eq is not None:
        out["linear_equilibrium"] = decay_of(p.linear_r_eq[along], p.linear_stress[along],
                                             edges_of(p.linear_r_eq[along]), rec.seed, n_boot)
    out["lame"] = (lame_decay(rec, p, edges), (math.nan, math.nan))
    return out


@scene_claim("fig3f", "main text, Fig. 3f and p. 4",
             "the NSIM stress decays as r^-2 along the contraction direction (rope-like), "
             "not as the r^-3 of a linear material",
             "σ ∝ r^-2", _SCENE,
             "along-class probes, binned in log r (8 bins), r in the reference frame; NSIM's stress on its "
             "ok probes; the same bins for the linear-spring control and the Lamé solution; 'r^-2' read as an "
             "exponent in [1.5, 2.5]")
def _fig3f(records: dict) -> Outcome:
    recs = records_of(records, "ellipsoid-cell")
    fits = {r.seed: _decays(r, DECAY_BOOT if len(recs) == 1 else 0) for r in recs}

    def est(name):
        return seed_estimate(recs, lambda r: fits[r.seed][name][0] if name in fits[r.seed] else math.nan,
                             interval_of_one=lambda r: fits[r.seed][name][1] if name in fits[r.seed] else None)

    nsim, true = est("nsim"), est("true")
    controls = {"linear springs": est("linear"), "linear springs, equilibrium frame": est("linear_equilibrium"),
                "Lamé": est("lame")}
    gap = seed_estimate(recs, lambda r: fits[r.seed]["linear"][0] - fits[r.seed]["nsim"][0]
                        if "linear" in fits[r.seed] else math.nan)
    checks: list[Check] = [within(nsim, 1.5, 2.5, "NSIM decay exponent along the axis"),
                           at_least(gap, 0.0, "linear control's exponent minus NSIM's")]
    checks.append(at_least(gap, 0.0, "NSIM decays more slowly than the linear control", form="corrected"))
    return Outcome(nsim, tuple(checks),
                   f"NSIM p = {nsim.text()}, true p = {true.text()}; equilibrium frame: NSIM "
                   f"{est('nsim_equilibrium').text()}, true {est('true_equilibrium').text()}; linear springs "
                   f"{controls['linear springs'].text()} (equilibrium frame "
                   f"{controls['linear springs, equilibrium frame'].text()}), Lamé {controls['Lamé'].text()}",
                   corrected=f"σ_NSIM ∝ r^-p with p = {nsim.text()}, slower than the linear control "
                             f"(gap {gap.text()})",
                   controls=controls, beside={"true stress": true, "true stress, equilibrium frame":
                                              est("true_equilibrium"), "NSIM stress, equilibrium frame":
                                              est("nsim_equilibrium"), "linear minus NSIM": gap})
