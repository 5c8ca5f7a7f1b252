"""How often the reported stress intervals cover the truth: the acceptance measurement of the pipeline.

For each law × QPD noise level × seed, :func:`measure_coverage` generates a synthetic
experiment (:func:`make_synthetic`) whose near-cell locations have stiffening ratios
q = k_lin / k0 drawn log-uniformly in ``ratio_range`` (well inside the remote reference,
which stops at ``stiffening_target`` × k0), plus locations that NSIM must flag: one at
q = ``beyond_ratio`` (stiffer than any reference point) and two unstressed controls.
It runs traces → reference → calibration → stress map and counts

* **applicable points**: where NSIM applies to the true field (``truth["applies_true"]``);
* **covered (input, total)**, the acceptance criterion: applicable points carrying a stress
  whose total interval (measurement and calibration, and NSIM's method error) holds the input
  stress σ_in, the stress the generator put there. This is what a user reads;
* **covered (exact)**: applicable points whose measurement-and-calibration interval holds the
  *exact-NSIM* stress a_model · F_eff_true, where a_model is the generator's exact
  a(R) = (S/F_s)·S(R k0)/S̃(R k0) (:func:`~nsim_theory.inference._synthetic.model_a`, derived
  from its bulk and probe models, never from :func:`calibrate`) averaged in ln over the
  stiffening range the calibration used: the pipeline without NSIM's own error;
* **covered (input, measurement part)**: the input stress inside the measurement-and-calibration
  interval alone, for comparison (a location at stiffening ratio R has exactly
  σ_in = a(R)·F_eff, so one constant a misses it where a(R) drifts); where NSIM's assumption
  holds, |a(R)/a_model − 1| <= ``assumption_tol``, it is counted separately;
* **widths**: high/low of the total and of the measurement intervals (median, 90th percentile);
* **regime agreement**: the data's regime (:func:`~nsim_theory.inference.method_error`) equal to
  the law-level theory's at the true stiffening ratio;
* **strong regime**: points with |a(R)/a_∞ − 1| <= ``assumption_tol``, a_∞ = (S/F_s)/b
  from the law's symbolic strong regime;
* **flag agreement**: the points flagged (not ``ok``) are exactly those where NSIM does not
  apply.

Randomness only through the seeds: a run is reproducible from (law, noise, seed).
"""

from __future__ import annotations

import math
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import Sequence

import numpy as np

from ..laws import Law, as_law
from ._calibration import calibrate, macro_modulus
from ._reference import combine_remote
from ._method import regime_of, theory_local_factor
from ._stress import infer_stress
from ._synthetic import bracket_increasing, make_synthetic, solve_increasing
from ._traces import process_traces

__all__ = ["CoverageRun", "CoverageCell", "CoverageResult", "measure_coverage", "DEFAULT_LAWS"]

#: The laws of the acceptance measurement (catalog names; default parameters).
DEFAULT_LAWS: tuple[str, ...] = ("exponential", "powerlaw_buckling", "cubic", "wlc")


@dataclass(frozen=True)
class CoverageRun:
    """One synthetic experiment (law, noise, seed) and what the pipeline made of it."""

    law: str
    noise: float
    seed: int
    calibration_status: str
    a_Pa_per_pN: float
    a_err_Pa_per_pN: float
    a_exact_Pa_per_pN: float    # the generator's exact a over the calibrated range (model_a, not calibrate())
    stiffening_range: tuple[float, float]
    n_points: int               # near-cell locations
    n_applicable: int           # where NSIM applies to the true field
    n_covered: int              # applicable, recovered, interval holds a_exact F_eff_true
    n_covered_input: int        # ... holds the input stress
    n_flag_mismatch: int        # flagged where NSIM applies, or carries a stress where it does not
    ratio: tuple[float, ...] = field(repr=False)          # true k_lin / k0 (inf: controls have 1)
    flag: tuple[str, ...] = field(repr=False)
    applies_true: tuple[bool, ...] = field(repr=False)
    truth_Pa: tuple[float, ...] = field(repr=False)       # a_exact F_eff_true
    input_Pa: tuple[float, ...] = field(repr=False)
    stress_Pa: tuple[float, ...] = field(repr=False)
    stress_low_Pa: tuple[float, ...] = field(repr=False)
    stress_high_Pa: tuple[float, ...] = field(repr=False)
    a_model_Pa_per_pN: float = math.nan   # generator's exact a over the calibrated range (no calibrate())
    a_strong_Pa_per_pN: float = math.nan  # (S/F_s)/b
    n_assumption: int = 0       # applicable points where |a(R)/a_model - 1| <= assumption_tol
    n_covered_assumption: int = 0   # ... whose interval holds the input stress
    n_strong: int = 0           # applicable points where |a(R)/a_strong - 1| <= assumption_tol
    n_covered_strong: int = 0   # ... whose interval holds the input stress
    n_covered_total: int = 0    # applicable, recovered, total interval holds the input stress
    n_regime: int = 0           # applicable points carrying a stress
    n_regime_agree: int = 0     # ... whose data regime is the theory's at the true ratio
    stress_meas_low_Pa: tuple[float, ...] = field(default=(), repr=False)    # measurement-and-calibration part
    stress_meas_high_Pa: tuple[float, ...] = field(default=(), repr=False)
    regime: tuple[str, ...] = field(default=(), repr=False)          # from the data
    regime_true: tuple[str, ...] = field(default=(), repr=False)     # the theory's at the true ratio
    exponent: tuple[float, ...] = field(default=(), repr=False)      # n = d ln σ / d ln F from the data
    exponent_true: tuple[float, ...] = field(default=(), repr=False)  # the theory's at the true ratio

    @property
    def a_pull(self) -> float:
        """(ln a − ln a_exact) / (error of ln a): how far a lands, in its own errors."""
        if not (self.a_err_Pa_per_pN > 0 and math.isfinite(self.a_exact_Pa_per_pN)):
            return math.nan
        return math.log(self.a_Pa_per_pN / self.a_exact_Pa_per_pN) / (self.a_err_Pa_per_pN / self.a_Pa_per_pN)


@dataclass(frozen=True)
class CoverageCell:
    """The runs of one law × noise level pooled over seeds."""

    law: str
    noise: float
    seeds: tuple[int, ...]
    n_points: int
    n_applicable: int
    n_covered: int
    n_covered_input: int
    n_flag_mismatch: int
    n_calibration_failed: int
    a_ratio_mean: float          # mean of a / a_exact over seeds
    a_ratio_max_dev: float       # largest |a / a_exact − 1|
    a_pull_max: float            # largest |ln a − ln a_exact| / its error
    a_rel_err_mean: float        # mean reported relative error of a
    n_assumption: int = 0
    n_covered_assumption: int = 0
    n_strong: int = 0
    n_covered_strong: int = 0
    n_covered_total: int = 0
    width_total: tuple[float, float] = (math.nan, math.nan)   # median, 90th percentile of high/low
    width_meas: tuple[float, float] = (math.nan, math.nan)
    n_regime: int = 0
    n_regime_agree: int = 0

    @property
    def coverage_total(self) -> float:
        """Coverage of the input stress by the total intervals: the acceptance criterion."""
        return self.n_covered_total / self.n_applicable if self.n_applicable else math.nan

    @property
    def regime_agreement(self) -> float:
        return self.n_regime_agree / self.n_regime if self.n_regime else math.nan

    @property
    def coverage_assumption(self) -> float:
        """Coverage of the input stress where NSIM's constant-a assumption holds."""
        return self.n_covered_assumption / self.n_assumption if self.n_assumption else math.nan

    @property
    def coverage_strong(self) -> float:
        return self.n_covered_strong / self.n_strong if self.n_strong else math.nan

    @property
    def coverage(self) -> float:
        return self.n_covered / self.n_applicable if self.n_applicable else math.nan

    @property
    def coverage_input(self) -> float:
        return self.n_covered_input / self.n_applicable if self.n_applicable else math.nan

    @property
    def flags_agree(self) -> bool:
        return self.n_flag_mismatch == 0


@dataclass(frozen=True)
class CoverageResult:
    """Coverage per law × noise level (``cells``) and every run behind it (``runs``)."""

    cells: tuple[CoverageCell, ...]
    runs: tuple[CoverageRun, ...] = field(repr=False)
    settings: dict = field(default_factory=dict)
    target: float = 0.9

    def cell(self, law: str, noise: float) -> CoverageCell:
        for c in self.cells:
            if c.law == law and c.noise == noise:
                return c
        raise KeyError((law, noise))

    def passes(self, law: str | None = None) -> bool:
        """In every cell (of ``law``): input coverage by the total intervals and exact-NSIM coverage by
        the measurement part >= ``target``, and exact flag agreement."""
        cs = [c for c in self.cells if law is None or c.law == law]
        return bool(cs) and all(self._passes(c) for c in cs)

    def _passes(self, c: CoverageCell) -> bool:
        """Input coverage by the total intervals, exact-NSIM coverage by the measurement part, and flags."""
        return c.coverage_total >= self.target and c.coverage >= self.target and c.flags_agree

    def to_dict(self) -> dict:
        cells = []
        for c in self.cells:
            d = asdict(c)
            d.update(coverage=c.coverage, coverage_input=c.coverage_input, flags_agree=c.flags_agree,
                     coverage_assumption=c.coverage_assumption, coverage_strong=c.coverage_strong,
                     coverage_total=c.coverage_total, regime_agreement=c.regime_agreement,
                     passes=self._passes(c))
            cells.append(d)
        runs = []
        for r in self.runs:
            d = asdict(r)
            d["a_pull"] = r.a_pull
            runs.append(d)
        return {"target": self.target, "settings": dict(self.settings), "cells": cells, "runs": runs}

    def table(self) -> str:
        """A plain-text table, one line per law × noise level.

        ``input``: coverage of the input stress by the total intervals (the criterion) and by the
        measurement part alone; ``exact``: of a_model·F_eff by the measurement part; ``width``:
        median and 90th percentile of high/low, total and measurement part; ``regime``: the share
        of points whose data regime is the theory's.
        """
        head = (f"{'law':18s} {'noise':>6s} {'seeds':>5s} {'appl':>5s} {'input':>6s} {'(meas)':>6s} "
                f"{'exact':>6s} {'width':>6s} {'p90':>6s} {'(meas)':>6s} {'p90':>6s} {'regime':>6s} "
                f"{'flags':>6s} {'a/a_mod':>7s} {'a err':>6s} {'max pull':>8s}  pass")
        lines = [head]
        for c in self.cells:
            lines.append(f"{c.law:18s} {c.noise:6.3g} {len(c.seeds):5d} {c.n_applicable:5d} "
                         f"{c.coverage_total:6.3f} {c.coverage_input:6.3f} {c.coverage:6.3f} "
                         f"{c.width_total[0]:6.3f} {c.width_total[1]:6.3f} {c.width_meas[0]:6.3f} "
                         f"{c.width_meas[1]:6.3f} {c.regime_agreement:6.3f} "
                         f"{'ok' if c.flags_agree else str(c.n_flag_mismatch) + ' bad':>6s} "
                         f"{c.a_ratio_mean:7.4f} {100 * c.a_rel_err_mean:5.2f}% {c.a_pull_max:8.2f}  "
                         f"{'yes' if self._passes(c) else 'NO'}")
        return "\n".join(lines)


def _stress_for_ratios(law: Law, ratios: np.ndarray, stress_scale_Pa: float) -> np.ndarray:
    """The tension σ with f'(f⁻¹(σ / S)) = q k0 for each stiffening ratio q (S = stress scale)."""
    target = np.asarray(ratios, dtype=float) * law.k0
    hi = bracket_increasing(law.np.df, target, +1.0, law.domain[1])
    x0 = solve_increasing(law.np.df, target, np.zeros(target.size), hi, iters=80)
    return stress_scale_Pa * law.np.f(x0)


def _law_key(law: Law) -> int:
    return zlib.crc32(str(law).encode())


def _one_run(law_name: str, noise: float, seed: int, points: int, ratio_range: tuple[float, float],
             beyond_ratio: float, synthetic_options: dict, trace_options: dict,
             stress_options: dict, assumption_tol: float = 0.02) -> CoverageRun:
    law = as_law(law_name)
    gen = np.random.default_rng([seed, _law_key(law)])
    S = float(synthetic_options.get("stress_scale_Pa", 10.0))
    q = np.exp(gen.uniform(math.log(ratio_range[0]), math.log(ratio_range[1]), points))
    q = np.concatenate([q, [beyond_ratio]])
    sig = np.concatenate([_stress_for_ratios(law, q, S), [0.0, 0.0]])
    ratio = np.concatenate([q, [1.0, 1.0]])
    r = np.geomspace(3.0, 30.0, sig.size)
    opts = dict(stress_scale_Pa=S, n_remote=10)
    opts.update(synthetic_options)
    d = make_synthetic(law, r, sig, noise=noise, rng=gen, **opts)
    res = process_traces(d.traces, d.setups, **trace_options)
    ref = combine_remote([v for k, v in res.items() if k.startswith("remote")])
    cal = calibrate(ref, macro_modulus(d.macro["strain"], d.macro["stress_Pa"]))
    truth = d.truth
    applies = np.asarray(truth["applies_true"], dtype=bool)
    F_true = np.asarray(truth["F_eff_true_pN"], dtype=float)
    n = sig.size
    nan = (math.nan,) * n
    a_strong = d.a_asymptotic_Pa_per_pN
    if not cal.success:
        exact = d.a_exact_Pa_per_pN * F_true
        return CoverageRun(law.name, noise, seed, cal.status, math.nan, math.nan, d.a_exact_Pa_per_pN,
                           cal.stiffening_range, n, int(applies.sum()), 0, 0, int(applies.sum()),
                           tuple(ratio), ("calibration_failed",) * n, tuple(bool(x) for x in applies),
                           tuple(exact), tuple(sig), nan, nan, nan, a_strong_Pa_per_pN=a_strong)
    # the exact a over the range the calibration picked, from the generator's models (not calibrate())
    a_model = d.a_over(*cal.stiffening_range)
    exact = a_model * F_true
    a_point = np.where(applies, d.a_of_ratio(np.where(applies, ratio, 2.0)), np.nan)
    with np.errstate(invalid="ignore"):
        assumed = applies & (np.abs(a_point / a_model - 1) <= assumption_tol)
        strong = applies & (np.abs(a_point / a_strong - 1) <= assumption_tol)
    cells = [res[f"cell_{i + 1:02d}"] for i in range(n)]
    sm = infer_stress(r, [c.k_lin_pN_per_um for c in cells], [c.k_lin_err_pN_per_um for c in cells],
                      ref, cal, k_lin_windows=[c.k_lin_windows for c in cells], **stress_options)
    ok = sm.applies
    with np.errstate(invalid="ignore"):
        cov = ok & applies & (sm.stress_meas_low_Pa <= exact) & (exact <= sm.stress_meas_high_Pa)
        cov_in = ok & applies & (sm.stress_meas_low_Pa <= sig) & (sig <= sm.stress_meas_high_Pa)
        cov_tot = ok & applies & (sm.stress_low_Pa <= sig) & (sig <= sm.stress_high_Pa)
    judged = ok & applies
    n_true = np.full(n, np.nan)
    n_true[judged] = theory_local_factor(law, ratio[judged])[1]
    regime_true = np.where(judged, regime_of(n_true), "")
    return CoverageRun(law.name, noise, seed, cal.status, cal.a_Pa_per_pN, cal.a_err_Pa_per_pN,
                       a_model, cal.stiffening_range, n, int(applies.sum()), int(cov.sum()),
                       int(cov_in.sum()), int(np.sum(ok != applies)), tuple(float(x) for x in ratio),
                       tuple(str(f) for f in sm.flag), tuple(bool(x) for x in applies),
                       tuple(float(x) for x in exact), tuple(float(x) for x in sig),
                       tuple(float(x) for x in sm.stress_Pa), tuple(float(x) for x in sm.stress_low_Pa),
                       tuple(float(x) for x in sm.stress_high_Pa), a_model_Pa_per_pN=a_model,
                       a_strong_Pa_per_pN=a_strong, n_assumption=int(assumed.sum()),
                       n_covered_assumption=int((cov_in & assumed).sum()), n_strong=int(strong.sum()),
                       n_covered_strong=int((cov_in & strong).sum()), n_covered_total=int(cov_tot.sum()),
                       n_regime=int(judged.sum()), n_regime_agree=int(np.sum(judged & (sm.regime == regime_true))),
                       stress_meas_low_Pa=tuple(float(x) for x in sm.stress_meas_low_Pa),
                       stress_meas_high_Pa=tuple(float(x) for x in sm.stress_meas_high_Pa),
                       regime=tuple(str(x) for x in sm.regime), regime_true=tuple(str(x) for x in regime_true),
                       exponent=tuple(float(x) for x in np.where(ok, sm.method.exponent, np.nan)),
                       exponent_true=tuple(float(x) for x in n_true))


def _widths(runs: list[CoverageRun], meas: bool) -> tuple[float, float]:
    """Median and 90th percentile of high/low over the applicable points carrying a stress."""
    w = [hi / lo for r in runs for f, a, lo, hi in zip(
        r.flag, r.applies_true, r.stress_meas_low_Pa if meas else r.stress_low_Pa,
        r.stress_meas_high_Pa if meas else r.stress_high_Pa) if f == "ok" and a]
    return (float(np.median(w)), float(np.quantile(w, 0.9))) if w else (math.nan, math.nan)


def _pool(law: str, noise: float, runs: list[CoverageRun]) -> CoverageCell:
    good = [r for r in runs if r.calibration_status == "ok"]
    ratios = np.array([r.a_Pa_per_pN / r.a_exact_Pa_per_pN for r in good]) if good else np.array([math.nan])
    pulls = np.array([abs(r.a_pull) for r in good]) if good else np.array([math.nan])
    rel = np.array([r.a_err_Pa_per_pN / r.a_Pa_per_pN for r in good]) if good else np.array([math.nan])
    return CoverageCell(law, noise, tuple(r.seed for r in runs), sum(r.n_points for r in runs),
                        sum(r.n_applicable for r in runs), sum(r.n_covered for r in runs),
                        sum(r.n_covered_input for r in runs), sum(r.n_flag_mismatch for r in runs),
                        len(runs) - len(good), float(np.mean(ratios)), float(np.max(np.abs(ratios - 1))),
                        float(np.max(pulls)), float(np.mean(rel)),
                        sum(r.n_assumption for r in runs), sum(r.n_covered_assumption for r in runs),
                        sum(r.n_strong for r in runs), sum(r.n_covered_strong for r in runs),
                        sum(r.n_covered_total for r in runs), _widths(runs, False), _widths(runs, True),
                        sum(r.n_regime for r in runs), sum(r.n_regime_agree for r in runs))


def measure_coverage(laws: Sequence[str] = DEFAULT_LAWS, noises: Sequence[float] = (0.002, 0.005), *,
                     seeds: int | Sequence[int] = 3, points: int = 12,
                     ratio_range: tuple[float, float] = (2.0, 20.0), beyond_ratio: float = 100.0,
                     synthetic_options: dict | None = None, trace_options: dict | None = None,
                     stress_options: dict | None = None, confidence: float = 0.95, target: float = 0.9,
                     assumption_tol: float = 0.02, workers: int = 1) -> CoverageResult:
    """Coverage of the stress intervals and agreement of the flags on synthetic data.

    Parameters
    ----------
    laws
        Catalog names of the laws (default parameters).
    noises
        QPD noise levels (fraction of each trace's largest voltage).
    seeds
        A count (seeds 0..n−1) or the seeds themselves.
    points
        Stressed near-cell locations per run where NSIM applies, at stiffening ratios
        drawn log-uniformly in ``ratio_range``; each run adds one location at
        ``beyond_ratio`` and two unstressed controls, which NSIM must flag.
    synthetic_options, trace_options, stress_options
        Passed to :func:`make_synthetic` (e.g. ``samples``), :func:`fit_trace`
        (e.g. ``n_bins``) and :func:`infer_stress`.
    confidence, target
        Level of the stress intervals, and the coverage a cell must reach to pass
        (:meth:`CoverageResult.passes`: of the input stress by the total intervals and of the
        exact-NSIM stress by the measurement part; also needs exact flag agreement).
    workers
        Processes to run the experiments in (results do not depend on it).
    """
    seed_list = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    jobs = [(str(law), float(nz), s) for law in laws for nz in noises for s in seed_list]
    common = (int(points), (float(ratio_range[0]), float(ratio_range[1])), float(beyond_ratio),
              dict(synthetic_options or {}), dict(trace_options or {}),
              {"confidence": float(confidence), **(stress_options or {})}, float(assumption_tol))
    if workers > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            futs = [ex.submit(_one_run, *j, *common) for j in jobs]
            runs = [f.result() for f in futs]
    else:
        runs = [_one_run(*j, *common) for j in jobs]
    cells = []
    for law in laws:
        for nz in noises:
            mine = [r for r, j in zip(runs, jobs) if j[0] == str(law) and j[1] == float(nz)]
            cells.append(_pool(mine[0].law, float(nz), mine))
    settings = {"laws": [str(x) for x in laws], "noises": [float(x) for x in noises], "seeds": seed_list,
                "points": int(points), "ratio_range": list(common[1]), "beyond_ratio": float(beyond_ratio),
                "synthetic_options": common[3], "trace_options": common[4], "stress_options": common[5],
                "assumption_tol": common[6]}
    return CoverageResult(tuple(cells), tuple(runs), settings, float(target))
