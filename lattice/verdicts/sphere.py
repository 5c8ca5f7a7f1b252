"""SI §3.2-3.3 and SI Fig. 7: a rigid sphere shrunk isotropically inside a clamped sphere (the
``pinned-sphere`` scene), probed at points log-uniform in r (the SI's "1000 random points").
"""

from __future__ import annotations

import math

import numpy as np

from .core import Outcome, at_least, at_most, records_of, scene_claim, within
from .measures import (DECAY_BOOT, correlation, decay_of, edges_of, fraction_within, lame_decay, probes_of, regression,
                       seed_estimate)

__all__: list[str] = []

_SCENE = ("pinned-sphere",)
_ALL = "every probe (log-uniform in r, the SI's random points); NSIM's stress on its ok probes"


@scene_claim("si.fig7c", "SI §3.2, SI Fig. 7c",
             "stress inferred with NSIM agrees with the measured stress over three decades",
             "excellent agreement (1000 random points)", _SCENE,
             f"{_ALL}; 'agrees' read as within a factor 2 at at least 90 % of them")
def _fig7c(records: dict) -> Outcome:
    recs = records_of(records, "pinned-sphere")

    def frac(rec):
        p = probes_of(rec)
        return fraction_within(p.sigma_nsim[p.ok], p.sigma_true[p.ok], 2.0)

    est = seed_estimate(recs, lambda r: frac(r)[0], interval_of_one=lambda r: frac(r)[1])
    theory = seed_estimate(recs, lambda r: fraction_within(probes_of(r).sigma_theory, probes_of(r).sigma_true, 2.0)[0])
    ok = seed_estimate(recs, lambda r: float(probes_of(r).ok.mean()))
    return Outcome(est, (at_least(est, 0.9, "fraction within x2"),),
                   f"within x2: {est.text()}; NSIM answers {ok.text()} of the probes",
                   corrected=f"within x2 at a fraction {est.text()}",
                   beside={"theory route (law's exact F_eff)": theory, "share of probes NSIM answers": ok})


def _decays(rec, n_boot: int) -> dict:
    p = probes_of(rec)
    edges = edges_of(p.r)
    out = {"true": decay_of(p.r, p.sigma_true, edges, rec.seed, n_boot),
           "true_equilibrium": decay_of(p.r_eq, p.sigma_true, edges_of(p.r_eq), rec.seed, n_boot),
           "nsim": decay_of(p.r[p.ok], p.sigma_nsim[p.ok], edges, rec.seed, n_boot),
           "lame": (lame_decay(rec, p, edges), (math.nan, math.nan))}
    if p.linear_stress is not None:
        out["linear"] = decay_of(p.r, p.linear_stress, edges, rec.seed, n_boot)
        if p.linear_r_eq is not None:
            out["linear_equilibrium"] = decay_of(p.linear_r_eq, p.linear_stress, edges_of(p.linear_r_eq), rec.seed,
                                                 n_boot)
    return out


@scene_claim("si.fig7e", "SI §3.2, SI Fig. 7e",
             "the stress is long-ranged and decays as r^-2 with the distance to the cell (rope-like)",
             "σ ∝ r^-2", _SCENE,
             "every probe's true stress binned in log r (8 bins), r in the reference frame (the equilibrium "
             "frame beside it); the linear-spring control and Lamé on the same bins; 'r^-2' read as an exponent "
             "in [1.5, 2.5] and below the linear control's")
def _fig7e(records: dict) -> Outcome:
    recs = records_of(records, "pinned-sphere")
    fits = {r.seed: _decays(r, DECAY_BOOT if len(recs) == 1 else 0) for r in recs}

    def est(name):
        return seed_estimate(recs, lambda r: fits[r.seed][name][0] if name in fits[r.seed] else math.nan,
                             interval_of_one=lambda r: fits[r.seed][name][1] if name in fits[r.seed] else None)

    true = est("true")
    gap = seed_estimate(recs, lambda r: fits[r.seed]["linear"][0] - fits[r.seed]["true"][0]
                        if "linear" in fits[r.seed] else math.nan)
    controls = {"linear springs": est("linear"), "linear springs, equilibrium frame": est("linear_equilibrium"),
                "Lamé": est("lame")}
    checks = (within(true, 1.5, 2.5, "true decay exponent"),
              at_least(gap, 0.0, "linear control's exponent minus the true one"),
              at_least(gap, 0.0, "slower than the linear control", form="corrected"))
    return Outcome(true, checks,
                   f"true p = {true.text()} (equilibrium frame {est('true_equilibrium').text()}), NSIM p = "
                   f"{est('nsim').text()}; linear springs {controls['linear springs'].text()} (equilibrium frame "
                   f"{controls['linear springs, equilibrium frame'].text()}), Lamé {controls['Lamé'].text()}",
                   corrected=f"σ ∝ r^-p with p = {true.text()}, slower than the linear control (gap {gap.text()})",
                   controls=controls, beside={"true stress, equilibrium frame": est("true_equilibrium"),
                                              "NSIM stress": est("nsim"), "linear minus true": gap})


def _rho_claim(cid: str, pair: str, paper: float, get):
    @scene_claim(cid, "SI §3.3", f"Pearson log-log correlation ρ({pair}) = {paper:g}", f"{paper:g}", _SCENE,
                 "every probe with positive finite values (true stress, k_lin, r in the reference frame); "
                 "'=' read as within 0.1 of the paper's value")
    def compute(records: dict) -> Outcome:
        recs = records_of(records, "pinned-sphere")
        est = seed_estimate(recs, lambda r: correlation(*get(probes_of(r))).rho,
                            interval_of_one=lambda r: correlation(*get(probes_of(r))).ci)
        sign = at_least(est, 0.0, "positive", form="corrected") if paper > 0 else at_most(
            est, 0.0, "negative", form="corrected")
        checks = (within(est, paper - 0.1, paper + 0.1, f"ρ({pair})"), sign)
        return Outcome(est, checks, f"ρ({pair}) = {est.text()} against the paper's {paper:g}",
                       corrected=f"ρ({pair}) = {est.text()}")
    return compute


_rho_claim("si.3.3.rho_klin_r", "k_lin, r", -0.63, lambda p: (p.k_lin, p.r))
_rho_claim("si.3.3.rho_sigma_r", "σ_loc, r", 0.56, lambda p: (p.sigma_true, p.r))
_rho_claim("si.3.3.rho_klin_sigma", "k_lin, σ_loc", 0.97, lambda p: (p.k_lin, p.sigma_true))


def _reg(rec):
    p = probes_of(rec)
    return regression(p.sigma_nsim[p.ok], p.sigma_true[p.ok])       # SI §3.3: σ_loc on σ_NSIM


@scene_claim("si.3.3.regression_exponent", "SI §3.3",
             "the log-log regression of σ_loc on σ_NSIM has exponent 1.04, consistent with the ideal 1",
             "1.04", _SCENE, "NSIM's ok probes; σ_loc (true) regressed on σ_NSIM; read as within 0.1 of 1.04")
def _regression_exponent(records: dict) -> Outcome:
    recs = records_of(records, "pinned-sphere")
    est = seed_estimate(recs, lambda r: _reg(r).exponent,
                        interval_of_one=lambda r: (_reg(r).exponent - 1.96 * _reg(r).exponent_err,
                                                   _reg(r).exponent + 1.96 * _reg(r).exponent_err))
    checks = (within(est, 0.94, 1.14, "regression exponent"), within(est, 0.8, 1.2, "near 1 (within 0.2)",
                                                                     form="corrected"))
    return Outcome(est, checks, f"exponent {est.text()} against the paper's 1.04",
                   corrected=f"exponent {est.text()}")


@scene_claim("si.3.3.regression_prefactor", "SI §3.3",
             "the same regression's prefactor is 0.567 with the isotropic calibration",
             "0.567", _SCENE, "as the exponent; read as within a factor 1.25 of 0.567")
def _regression_prefactor(records: dict) -> Outcome:
    recs = records_of(records, "pinned-sphere")
    est = seed_estimate(recs, lambda r: _reg(r).prefactor,
                        interval_of_one=lambda r: (_reg(r).prefactor * math.exp(-1.96 * _reg(r).prefactor_log_err),
                                                   _reg(r).prefactor * math.exp(1.96 * _reg(r).prefactor_log_err)))
    checks = (within(est, 0.567 / 1.25, 0.567 * 1.25, "regression prefactor"),)
    return Outcome(est, checks, f"prefactor {est.text()} against the paper's 0.567",
                   corrected=f"prefactor {est.text()}")


def _error_between(p, lo: float, hi: float) -> float:
    """Median |ln(σ_NSIM/σ_true)| over NSIM's ok probes with lo <= k_lin/k0 < hi."""
    m = p.ok & (p.ratio >= lo) & (p.ratio < hi) & (p.sigma_true > 0) & (p.sigma_nsim > 0)
    return float(np.median(np.abs(np.log(p.sigma_nsim[m] / p.sigma_true[m])))) if m.sum() >= 3 else math.nan


@scene_claim("main.most_accurate_near_cell", "main text, Discussion; Fig. 3e",
             "close to the cell, high stiffening renders the technique most accurate",
             "most accurate where k_lin ≫ k0", _SCENE,
             "NSIM's ok probes split by stiffening: k_lin/k0 >= 10 against 2 <= k_lin/k0 < 10; accuracy = median "
             "|ln(σ_NSIM/σ_true)| (0: exact); the strongly stiffened error minus the crossover's, read as <= 0")
def _most_accurate_near_cell(records: dict) -> Outcome:
    recs = records_of(records, "pinned-sphere")
    strong = seed_estimate(recs, lambda r: _error_between(probes_of(r), 10.0, math.inf))
    cross = seed_estimate(recs, lambda r: _error_between(probes_of(r), 2.0, 10.0))
    diff = seed_estimate(recs, lambda r: _error_between(probes_of(r), 10.0, math.inf)
                         - _error_between(probes_of(r), 2.0, 10.0))
    return Outcome(diff, (at_most(diff, 0.0, "error at k_lin >= 10 k0 minus error at 2-10 k0"),),
                   f"median |ln σ_NSIM/σ_true|: {strong.text()} at k_lin >= 10 k0, {cross.text()} at 2-10 k0",
                   corrected=f"the error at k_lin >= 10 k0 minus that at 2-10 k0 is {diff.text()}",
                   beside={"error, k_lin >= 10 k0": strong, "error, 2 <= k_lin/k0 < 10": cross})
