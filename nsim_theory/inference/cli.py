"""``nsim infer``: the face of the inference pipeline (files, figures, JSON)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from ..errors import NsimError
from ._calibration import Calibration
from ._example import table1_example
from ._io import atomic_directory, atomic_write_text, json_text, write_csv
from ._method import regime_of
from ._pipeline import PipelineResult, read_locations, read_macro, read_traces, run_pipeline
from ._stress import StressMap
from ._synthetic import make_synthetic, power_law_field

__all__ = ["register", "run_infer"]


#: Defaults of the options (None in the parser, so a flag typed on the command line can be told apart
#: from one left alone: a flag that the chosen mode does not use is refused, never ignored).
DEFAULTS = {"a_err": 0.0, "seeds": 3, "points": 12, "workers": 1, "model": "spline",
            "confidence": 0.95, "n_boot": 4000, "calibration_boot": 200, "seed": 0}

#: The options each mode uses (argparse dests); any other option given is an error.
MODE_OPTIONS = {
    "analyse": {"traces", "locations", "macro", "a", "a_err", "out", "stage_speed", "beta", "trap_stiffness",
                "model", "fallback_model", "confidence", "n_boot", "calibration_boot", "seed", "no_figures",
                "json", "law"},
    "example": {"example", "out", "confidence", "n_boot", "seed", "json"},
    "make_synthetic": {"make_synthetic", "law", "noise", "seed", "json"},
    "coverage": {"coverage", "laws", "noise", "seeds", "points", "workers", "confidence", "json"},
}
_MODE_FLAG = {"analyse": "--traces/--locations", "example": "--example", "make_synthetic": "--make-synthetic",
              "coverage": "--coverage"}


def register(subparsers) -> None:
    """Add ``infer`` to the ``nsim`` command."""
    p = subparsers.add_parser(
        "infer", help="infer local stress from tweezer traces and bulk rheology (NSIM on data)",
        description="NSIM on measured data, in one of four modes: --traces/--locations with --macro (or --a) "
                    "analyses measurements; --example table1 fits the paper's Supplementary Table 1; "
                    "--make-synthetic DIR writes a dataset with a known answer; --coverage measures the "
                    "intervals' coverage on synthetic data. An option the chosen mode does not use is "
                    "refused (exit 2).",
        epilog="exit status: 0 done; 1 --coverage ran and a cell missed its target; 2 bad input "
               "(a bad file, a conflicting or unused option); 141 stdout closed early (e.g. piped into head).")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--example", choices=["table1"], help="run the paper's Supplementary Table 1")
    mode.add_argument("--make-synthetic", metavar="DIR", help="write a synthetic dataset with its truth")
    mode.add_argument("--coverage", action="store_true", default=None,
                      help="measure how often the stress intervals cover the truth on synthetic data "
                           "(the acceptance test of the pipeline); see --laws --noise --seeds --points")
    p.add_argument("--traces", help="folder of <trace_id>.csv (time_s, voltage_V) or one CSV with trace_id")
    p.add_argument("--locations", help="locations.csv (location_id, role, trace_id, r_um, ...)")
    cal = p.add_mutually_exclusive_group()
    cal.add_argument("--macro", help="bulk strain ramp CSV (strain, stress_Pa) to calibrate a")
    cal.add_argument("--a", type=float, help="known factor a in Pa/pN instead of calibrating with --macro")
    p.add_argument("--a-err", type=float, help="1-sigma error of --a (Pa/pN; default 0)")
    p.add_argument("--out", help="output folder (written atomically)")
    p.add_argument("--law", help="a catalog law: for --make-synthetic the data's law (default exponential); "
                                 "with --traces the law whose exact a(R) is reported beside the data's "
                                 "(a_theory_Pa_per_pN, regime_theory in stress.csv)")
    p.add_argument("--noise", type=float, nargs="+", default=None,
                   help="QPD noise (fraction of the largest voltage): one value for --make-synthetic "
                        "(default 0.002), one or more for --coverage (default 0.002 0.005)")
    p.add_argument("--laws", nargs="+", default=None,
                   help="laws for --coverage (default: exponential powerlaw_buckling cubic wlc)")
    p.add_argument("--seeds", type=int, help="seeds per law and noise level for --coverage (default 3)")
    p.add_argument("--points", type=int,
                   help="stressed locations per run for --coverage (default 12; plus 1 beyond the "
                        "reference, 2 controls)")
    p.add_argument("--workers", type=int, help="processes for --coverage (default 1)")
    p.add_argument("--stage-speed", type=float, help="default v_stage_um_per_s")
    p.add_argument("--beta", type=float, help="default beta_um_per_V")
    p.add_argument("--trap-stiffness", type=float, help="default k_trap_pN_per_um")
    p.add_argument("--model", choices=["spline", "odd", "quadratic", "polynomial"],
                   help="trace model (default spline; quadratic = the paper's V = a t^2 + b t); a trace the "
                        "model does not describe fails as poor_fit with the reason, unless --fallback-model")
    p.add_argument("--fallback-model", choices=["spline", "odd", "quadratic", "polynomial"],
                   help="model for the traces that --model does not describe (each such trace gets a note)")
    p.add_argument("--confidence", type=float, help="level of the intervals (default 0.95)")
    p.add_argument("--n-boot", type=int, help="bootstrap replicates of the decay fit (default 4000)")
    p.add_argument("--calibration-boot", type=int,
                   help="bootstrap replicates of the calibration of a with --macro (default 200)")
    p.add_argument("--seed", type=int, help="seed of every bootstrap and of --make-synthetic (default 0)")
    p.add_argument("--no-figures", action="store_true", default=None, help="write no figures")
    p.add_argument("--json", action="store_true", default=None, help="print a JSON summary")
    p.set_defaults(handler=run_infer)


def _flag(dest: str) -> str:
    return "--" + dest.replace("_", "-")


def _mode_of(args: argparse.Namespace) -> str:
    """The mode the options select, after refusing every option that mode does not use."""
    mode = ("coverage" if args.coverage else "example" if args.example
            else "make_synthetic" if args.make_synthetic else "analyse")
    given = [d for d, v in vars(args).items() if d not in ("handler", "command") and v is not None]
    unused = [d for d in given if d not in MODE_OPTIONS[mode]]
    if unused:
        users = [_MODE_FLAG[m] for m, opts in MODE_OPTIONS.items() if unused[0] in opts]
        raise NsimError(f"{_flag(unused[0])} does not apply to {_MODE_FLAG[mode]}"
                        + (f" (it is used by {' and '.join(users)})" if users else ""))
    for d, v in DEFAULTS.items():
        if getattr(args, d, None) is None:
            setattr(args, d, v)
    if not 0 < args.confidence < 1:
        raise NsimError(f"--confidence must lie in (0, 1), got {args.confidence}")
    for d in ("n_boot", "calibration_boot"):
        if getattr(args, d) < 0:
            raise NsimError(f"{_flag(d)} must be >= 0, got {getattr(args, d)}")
    if args.a_err != 0.0 and args.a is None:
        raise NsimError("--a-err needs --a (with --macro the error of a is computed)")
    if args.a is not None and not (args.a > 0 and args.a_err >= 0):
        raise NsimError(f"--a must be > 0 and --a-err >= 0, got {args.a} and {args.a_err}")
    return mode


def run_infer(args: argparse.Namespace) -> int:
    mode = _mode_of(args)
    if mode == "coverage":
        return _coverage(args)
    if mode == "example":
        return _example(args)
    if mode == "make_synthetic":
        return _synthetic(args)
    missing = [o for o, v in (("--traces", args.traces), ("--locations", args.locations),
                              ("--out", args.out)) if not v]
    if missing or (args.macro is None and args.a is None):
        raise NsimError(f"nsim infer needs {', '.join(missing) or '--macro or --a'} "
                        "(or --example table1, --make-synthetic DIR, or --coverage)")
    defaults = {k: v for k, v in (("v_stage_um_per_s", args.stage_speed), ("beta_um_per_V", args.beta),
                                  ("k_trap_pN_per_um", args.trap_stiffness)) if v is not None}
    locations = read_locations(args.locations, defaults=defaults)
    ids = [t for t in dict.fromkeys(locations["trace_id"]) if t]
    traces = read_traces(args.traces, ids)
    macro = read_macro(args.macro) if args.macro else None
    cal = Calibration.given(args.a, args.a_err, "--a") if args.a is not None else None
    res = run_pipeline(locations, traces, macro, calibration=cal, confidence=args.confidence,
                       n_boot=args.n_boot, calibration_boot=args.calibration_boot, seed=args.seed,
                       trace_options={"model": args.model, "fallback": args.fallback_model}, law=args.law)
    summary = _summary(res)
    with atomic_directory(args.out) as tmp:
        _write(res, tmp, summary)
        if not args.no_figures:
            _figures(res, tmp)
    if args.json:
        from ..cli import dump_json
        dump_json(__import__("json").loads(json_text(summary)))     # NaN as null, numpy values as JSON's
    else:
        print(res.message)
        print(stress_table(res.stress))
        print(f"wrote {args.out}")
    return 0


def stress_table(s: StressMap) -> str:
    """One line per location: its stiffening ratio and regime, the stress with its total interval,
    and the two parts as percentages of the stress (measurement and calibration, method)."""
    def pct(lo: float, hi: float, v: float) -> str:
        return f"-{100 * (1 - lo / v):4.1f}/+{100 * (hi / v - 1):5.1f} %"
    theory = bool(np.any(np.isfinite(s.a_theory_Pa_per_pN)))
    total = f"total {100 * s.confidence:g} % interval"
    lines = [f"{'location':12s} {'r_um':>7s} {'k/k0':>7s} {'regime':9s} {'stress_Pa':>10s} {total:>23s} "
             f"{'measurement':>16s} {'method':>16s}" + (f" {'a_data':>7s} {'a_theory':>8s}" if theory else "")]
    for i, lid in enumerate(s.location_id):
        if s.flag[i] != "ok":
            lines.append(f"{str(lid):12s} {s.r_um[i]:7.3g} {s.ratio[i]:7.3g} {s.flag[i]}")
            continue
        v = s.stress_Pa[i]
        method = (pct(s.stress_method_low_Pa[i], s.stress_method_high_Pa[i], v)
                  if math.isfinite(s.stress_method_low_Pa[i]) else "unknown")
        line = (f"{str(lid):12s} {s.r_um[i]:7.3g} {s.ratio[i]:7.3g} {s.regime[i]:9s} {v:10.4g} "
                f"[{s.stress_low_Pa[i]:10.4g}, {s.stress_high_Pa[i]:10.4g}] "
                f"{pct(s.stress_meas_low_Pa[i], s.stress_meas_high_Pa[i], v)} {method:>16s}"
                + ("*" if s.method_extrapolated[i] else ""))
        if theory:
            line += f" {s.a_local_Pa_per_pN[i]:7.4g} {s.a_theory_Pa_per_pN[i]:8.4g}"
        lines.append(line)
    if np.any(s.method_extrapolated):
        lines.append("* the k_lin interval leaves the range of the data's a(R): the method part is extrapolated")
    return "\n".join(lines)


_POINT_KEYS = ("location_id", "r_um", "ratio", "regime", "stress_Pa", "stress_low_Pa", "stress_high_Pa",
               "stress_meas_low_Pa", "stress_meas_high_Pa", "stress_method_low_Pa", "stress_method_high_Pa",
               "a_local_Pa_per_pN", "a_theory_Pa_per_pN", "regime_theory", "method_extrapolated", "flag")


def _summary(res: PipelineResult) -> dict:
    c, d, m = res.calibration, res.decay, res.master
    me, cols, ok = res.stress.method, res.stress.columns(), res.stress.applies
    return {
        "message": res.message, "success": res.success,
        "traces": {s: sum(r.status == s for r in res.traces.values())
                   for s in sorted({r.status for r in res.traces.values()})},
        "trace_notes": sum(bool(r.notes) for r in res.traces.values()),
        "reference": {"n_curves": len(res.reference.trace_ids), "k0_pN_per_um": res.reference.k0_pN_per_um,
                      "k0_err_pN_per_um": res.reference.k0_err_pN_per_um,
                      "force_max_pN": res.reference.force_max_pN},
        "calibration": {"status": c.status, "a_Pa_per_pN": c.a_Pa_per_pN, "a_err_Pa_per_pN": c.a_err_Pa_per_pN,
                        "stiffening_range": list(c.stiffening_range), "stress_range_Pa": list(c.stress_range_Pa),
                        "force_range_pN": list(c.force_range_pN), "exponent_macro": c.exponent_macro,
                        "n_boot": c.n_boot, "ln_a_err_boot": c.ln_a_err_boot,
                        "exponent_micro": c.exponent_micro, "message": c.message},
        "stress": {"n_locations": int(res.stress.r_um.size), "n_applies": int(res.stress.applies.sum()),
                   "flags": {f: int(np.sum(res.stress.flag == f)) for f in sorted(set(res.stress.flag))},
                   "regimes": {g: int(np.sum(res.stress.regime[ok] == g)) for g in sorted(set(res.stress.regime[ok]))},
                   "method_source": me.source if me is not None else "none",
                   "method_message": me.message if me is not None else "",
                   "confidence": res.stress.confidence,
                   "locations": [{k: v[i] for k, v in cols.items() if k in _POINT_KEYS}
                                 for i in range(res.stress.r_um.size)]},
        "decay": {"success": d.success, "decay_exponent": d.decay_exponent, "ci": list(d.ci),
                  "ci_method": d.ci_method, "ci_bootstrap": list(d.ci_bootstrap), "ci_t": list(d.ci_t),
                  "consistent_with_r-2": d.success and d.consistent_with(2.0),
                  "consistent_with_r-3": d.success and d.consistent_with(3.0), "message": d.message},
        "master_curve": {"success": m.success, "collapse_rms_log": m.collapse_rms_log,
                         "baseline_rms_log": m.baseline_collapse_rms_log, "message": m.message},
    }


def _write(res: PipelineResult, out: Path, summary: dict) -> None:
    tr = list(res.traces.values())
    write_csv(out / "traces.csv", {
        "trace_id": [t.trace_id for t in tr], "status": [t.status for t in tr],
        "message": [t.message.replace(",", ";") for t in tr],
        "notes": [" | ".join(t.notes).replace(",", ";") for t in tr], "n_points": [t.n_points for t in tr],
        "n_nan": [t.n_nan for t in tr], "model": [t.model for t in tr], "degree": [t.degree for t in tr],
        "r2": [t.r2 for t in tr], "residual_rms_V": [t.residual_rms_V for t in tr],
        "k_lin_pN_per_um": [t.k_lin_pN_per_um for t in tr],
        "k_lin_err_pN_per_um": [t.k_lin_err_pN_per_um for t in tr],
        "k_lin_window_s": [t.k_lin_window_s for t in tr], "force_max_pN": [t.force_max_pN for t in tr]})
    ok = [t for t in tr if t.success]
    write_csv(out / "curves.csv", {
        "trace_id": [t.trace_id for t in ok for _ in t.time_s],
        "time_s": np.concatenate([t.time_s for t in ok]) if ok else [],
        "displacement_um": np.concatenate([t.displacement_um for t in ok]) if ok else [],
        "force_pN": np.concatenate([t.force_pN for t in ok]) if ok else [],
        "k_nl_pN_per_um": np.concatenate([t.k_nl_pN_per_um for t in ok]) if ok else []})
    ref = res.reference
    write_csv(out / "reference.csv", {"force_pN": ref.force_pN, "k_nl_pN_per_um": ref.k_nl_pN_per_um,
                                      "log_spread": ref.log_spread, "log_sem": ref.log_sem,
                                      "n_curves": ref.n_curves})
    if res.macro is not None:
        write_csv(out / "macro.csv", {"strain": res.macro.strain, "stress_Pa": res.macro.stress_Pa,
                                      "K_Pa": res.macro.K_Pa})
    write_csv(out / "stress.csv", res.stress.columns())
    me = res.stress.method
    if me is not None and me.curve_ratio.size:
        th = me.curve_a_theory_Pa_per_pN if me.curve_a_theory_Pa_per_pN.size else np.full(me.curve_ratio.size, np.nan)
        write_csv(out / "local_factor.csv", {
            "ratio": me.curve_ratio, "a_Pa_per_pN": me.curve_a_Pa_per_pN, "ln_a_err": me.curve_err,
            "exponent": me.curve_exponent, "regime": regime_of(me.curve_exponent), "a_theory_Pa_per_pN": th})
    atomic_write_text(out / "summary.json", json_text(summary))


def _figures(res: PipelineResult, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = res.stress
    ok = s.applies
    fig, ax = plt.subplots(figsize=(4.5, 3.5))
    if ok.any():
        ax.errorbar(s.r_um[ok], s.stress_Pa[ok], yerr=[s.stress_Pa[ok] - s.stress_low_Pa[ok],
                    s.stress_high_Pa[ok] - s.stress_Pa[ok]], fmt="o", label="NSIM")
        if res.decay.success:
            rr = np.geomspace(s.r_um[ok].min(), s.r_um[ok].max(), 50)
            ax.plot(rr, res.decay.prefactor * rr ** -res.decay.decay_exponent, "-",
                    label=f"r^-{res.decay.decay_exponent:.2f}")
            ax.plot(rr, s.stress_Pa[ok].max() * (rr / rr[0]) ** -2.0, "k--", lw=0.8, label="slope -2")
    ax.set(xscale="log", yscale="log", xlabel="r (µm)", ylabel="σ (Pa)", title="Fig. 4b: stress vs distance")
    ax.legend(fontsize=7)
    fig.tight_layout(); fig.savefig(out / "fig4b_stress_vs_r.png", dpi=120); plt.close(fig)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(8, 3.5))
    ref = res.reference
    a1.plot(ref.force_pN[1:], ref.k_nl_pN_per_um[1:], "k-", lw=2, label="remote reference")
    a2.plot(ref.force_pN[1:], ref.k_nl_pN_per_um[1:], "k-", lw=2, label="remote reference")
    for i, lid in enumerate(s.location_id):
        if not ok[i]:
            continue
        j = list(res.locations["location_id"]).index(lid)
        tr = res.traces.get(str(res.locations["trace_id"][j]))
        if tr is None or not tr.success:
            continue
        a1.plot(tr.force_pN[1:], tr.k_nl_pN_per_um[1:], lw=0.8)
        a2.plot(tr.force_pN[1:] + s.F_eff_pN[i], tr.k_nl_pN_per_um[1:], lw=0.8)
    a1.set(xscale="log", yscale="log", xlabel="F (pN)", ylabel="k_nl (pN/µm)", title="Fig. 4c")
    a2.set(xscale="log", yscale="log", xlabel="F + F_eff (pN)", ylabel="k_nl (pN/µm)",
           title=f"Fig. 4d: rms {res.master.collapse_rms_log:.3f}")
    a1.legend(fontsize=7)
    fig.tight_layout(); fig.savefig(out / "fig4cd_master_curve.png", dpi=120); plt.close(fig)
    c = res.calibration
    if c.ratio_grid.size:
        fig, ax = plt.subplots(figsize=(4.5, 3.5))
        ax.plot(c.ratio_grid, c.a_of_ratio, "-", color="0.6", label="a(R)")
        ax.plot(c.ratio_grid[c.in_range], c.a_of_ratio[c.in_range], "o", ms=3, label="shared power law")
        ax.axhline(c.a_Pa_per_pN, color="k", lw=0.8)
        me = res.stress.method
        if me is not None and me.source == "data" and me.curve_ratio.size:
            band = np.exp(me.z * me.curve_err)
            ax.fill_between(me.curve_ratio, me.curve_a_Pa_per_pN / band, me.curve_a_Pa_per_pN * band,
                            color="C1", alpha=0.25, label="local a(R), 95 %")
            if me.curve_a_theory_Pa_per_pN.size:
                ax.plot(me.curve_ratio, me.curve_a_theory_Pa_per_pN, "k--", lw=0.8, label="theory (--law)")
        ax.set(xscale="log", xlabel="stiffening ratio R = K/K0 = k_nl/k0", ylabel="a = σ/F (Pa/pN)",
               title="calibration (SI §1.3)")
        ax.legend(fontsize=7)
        fig.tight_layout(); fig.savefig(out / "calibration.png", dpi=120); plt.close(fig)


def _example(args: argparse.Namespace) -> int:
    gels = table1_example(n_boot=args.n_boot, confidence=args.confidence, seed=args.seed)
    summary = {"example": "table1", "source": "Han et al., Supplementary Table 1 and SI §1.3",
               "model": "sigma = a F_eff ~ r^-p, least squares in log-log; ci: bootstrap over rows; "
                        "ci_t: OLS t-interval", "gels": [g.summary() for g in gels],
               "regime": "unknown", "method_error": None, "method_note": TABLE1_METHOD_NOTE}
    if args.out:
        with atomic_directory(args.out) as tmp:
            atomic_write_text(tmp / "table1_decay.json", json_text(summary))
            write_csv(tmp / "table1_stress.csv", {
                "gel": [g.name for g in gels for _ in g.r_um], "r_um": np.concatenate([g.r_um for g in gels]),
                "F_eff_pN": np.concatenate([g.F_eff_pN for g in gels]),
                "stress_Pa": np.concatenate([g.stress_Pa for g in gels]),
                "regime": ["unknown" for g in gels for _ in g.r_um],
                "stress_method_low_Pa": [np.nan for g in gels for _ in g.r_um],
                "stress_method_high_Pa": [np.nan for g in gels for _ in g.r_um]})
    if args.json:
        from ..cli import dump_json
        dump_json(__import__("json").loads(json_text(summary)))
        return 0
    print(f"{'gel':10s} {'p':>6s}  {'reported CI':>16s}  {'t-interval':>16s}  r^-2?  r^-3?")
    for g in gels:
        d = g.decay
        tag = "b" if d.ci_method == "bootstrap" else "t"     # the bootstrap's, or the t-interval where it was unstable
        print(f"{g.name:10s} {d.decay_exponent:6.2f}  [{d.ci[0]:5.2f}, {d.ci[1]:5.2f}] {tag}  "
              f"[{d.ci_t[0]:5.2f}, {d.ci_t[1]:5.2f}]    {'yes' if d.consistent_with(2) else 'no ':5s}"
              f"  {'yes' if d.consistent_with(3) else 'no'}")
    print(f"regime and method error of each point: unknown. {TABLE1_METHOD_NOTE}")
    return 0


#: Why the Table 1 example has no regime or method error per point.
TABLE1_METHOD_NOTE = ("Supplementary Table 1 gives r and F_eff only; a point's regime and method error need "
                      "its k_lin/k0, or the gel's remote k_nl(F) and bulk K(sigma) curves, which the paper does "
                      "not tabulate (run nsim infer on the traces and the bulk ramp to get both)")


def _synthetic(args: argparse.Namespace) -> int:
    r = np.geomspace(3.0, 30.0, 10)
    sig = power_law_field(r, 100.0, 3.0, 2.0)
    r = np.concatenate([r, [5.0, 12.0]])
    sig = np.concatenate([sig, [0.0, 0.0]])          # two unstressed controls
    if args.noise is not None and len(args.noise) != 1:
        raise NsimError(f"--make-synthetic takes one --noise value, got {len(args.noise)}")
    noise = args.noise[0] if args.noise else 0.002
    data = make_synthetic(args.law or "exponential", r, sig, noise=noise, rng=args.seed)
    data.write(args.make_synthetic)
    info = {"wrote": args.make_synthetic, "law": str(data.law), "a_exact_Pa_per_pN": data.a_exact_Pa_per_pN,
            "a_asymptotic_Pa_per_pN": data.a_asymptotic_Pa_per_pN}
    if args.json:
        from ..cli import dump_json
        dump_json(__import__("json").loads(json_text(info)))
    else:
        print(f"wrote a synthetic dataset ({data.law}) to {args.make_synthetic}")
    return 0


def _coverage(args: argparse.Namespace) -> int:
    from ._coverage import DEFAULT_LAWS, measure_coverage
    if args.seeds < 1 or args.points < 1 or args.workers < 1:
        raise NsimError(f"--seeds, --points and --workers must be >= 1, got {args.seeds}, {args.points} "
                        f"and {args.workers}")
    laws = args.laws or list(DEFAULT_LAWS)
    noises = args.noise or [0.002, 0.005]
    res = measure_coverage(laws, noises, seeds=args.seeds, points=args.points, confidence=args.confidence,
                           workers=args.workers)
    if args.json:
        from ..cli import dump_json
        dump_json(__import__("json").loads(json_text(res.to_dict())))
    else:
        print(f"coverage of {100 * args.confidence:g} % stress intervals on synthetic data: input = the "
              f"input stress in the total interval (the criterion), (meas) in the measurement part alone, "
              f"exact = a_model * F_eff_true in the measurement part; width = high/low (median, p90); "
              f"target >= {100 * res.target:g} % for input and exact, and exact flags")
        print(res.table())
    return 0 if res.passes() else 1
