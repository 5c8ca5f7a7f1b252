"""Traces as instruments write them, on data from an independent trace model (``trace_model``).

Offsets, rest segments and inverted polarity are removed and noted; k_lin comes from a
noise-chosen window with an error that covers the truth; every trace model gives a value or a
per-trace reason; when the reference cannot be built the message names what the user gave.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nsim_theory.errors import DataError
from nsim_theory.inference import (Calibration, TraceSetup, fit_trace, make_synthetic, read_locations,
                                   read_traces, run_pipeline, write_csv)
from nsim_theory.cli import main

from trace_model import pull_trace, true_slope

# the three instruments of the pull statistics: trap of 0.8, 3 and 10 k0
SETUPS = [dict(k_trap=8.0, v_stage=2.0, samples=1600), dict(k_trap=30.0, v_stage=1.0, samples=2000),
          dict(k_trap=100.0, v_stage=1.0, samples=4000)]

FAULTS = {"offset": dict(offset=0.01), "rest before": dict(rest_before=0.2), "inverted": dict(invert=True),
          "rest after": dict(rest_after=0.3),
          "all four": dict(offset=0.01, rest_before=0.2, invert=True, rest_after=0.3)}
NOTE = {"offset": "QPD offset", "rest before": "rest before the pull", "inverted": "inverted polarity",
        "rest after": "rest after the pull"}


def _fit(law, ratio, noise, seed, setup, **faults):
    t, v, k_true = pull_trace(law, ratio, noise=noise, seed=seed, **setup, **faults)
    res = fit_trace(t, v, TraceSetup(setup["v_stage"], 1.0, setup["k_trap"]))
    return res, k_true


@pytest.mark.parametrize("fault", list(FAULTS))
@pytest.mark.parametrize("law", ["exp", "pole"])
def test_instrument_faults_are_removed_and_noted(fault, law):
    # 1 % QPD noise; a trap of 3 k0 and stiffening ratios 1.2-50, as the data set
    setup = SETUPS[1]
    for i, ratio in enumerate((1.2, 5.0, 20.0, 50.0)):
        res, k_true = _fit(law, ratio, 0.01, 100 + i, setup, **FAULTS[fault])
        assert res.success, (fault, ratio, res.status, res.message)
        names = [NOTE[f] for f in NOTE if f in fault or fault == "all four"]
        for name in names:
            assert any(n.startswith(name) for n in res.notes), (fault, ratio, res.notes)
        pull = (res.k_lin_pN_per_um - k_true) / res.k_lin_err_pN_per_um
        assert abs(pull) < 3.5, (fault, ratio, res.k_lin_pN_per_um, k_true, res.k_lin_err_pN_per_um)
        # the price of a fitted offset and start: at most 4x the error of the same pull without faults
        clean, _ = _fit(law, ratio, 0.01, 100 + i, setup)
        assert res.k_lin_err_pN_per_um < 4 * clean.k_lin_err_pN_per_um, (fault, ratio, res.k_lin_err_pN_per_um,
                                                                           clean.k_lin_err_pN_per_um)
        if "rest before" in names:
            assert abs(res.start_s - 0.2) < 0.02, res.start_s
        if "QPD offset" in names:
            vmax = float(np.max(np.abs(pull_trace(law, ratio, noise=0.0, seed=0, **setup)[1])))
            assert res.offset_V == pytest.approx(0.01 * vmax, rel=0.35), (res.offset_V, 0.01 * vmax)
        assert res.inverted == ("inverted polarity" in names)


def test_clean_traces_get_no_notes():
    # no fault, no note: the independent model at both noise levels and the project's generator
    from nsim_theory.inference._conditioning import condition_trace
    for law in ("exp", "pole"):
        for noise in (0.002, 0.01):
            for i, ratio in enumerate((1.2, 3.0, 10.0, 30.0, 50.0)):
                t, v, _ = pull_trace(law, ratio, noise=noise, seed=200 + i)
                c = condition_trace(t, v)
                assert c.notes == () and c.start_s == 0.0 and c.offset_V == 0.0, (law, noise, ratio, c.notes)
    for law in ("exponential", "powerlaw_buckling", "cubic", "wlc"):
        d = make_synthetic(law, np.geomspace(3, 30, 4), np.array([1.0, 3.0, 10.0, 20.0]), noise=0.005, rng=3,
                           n_remote=2)
        for tid, (t, v) in d.traces.items():
            assert condition_trace(t, v).notes == (), (law, tid, condition_trace(t, v).notes)


def _pulls():
    out = []
    seed = 1000
    for setup in SETUPS:
        for law in ("exp", "pole"):
            for noise in (0.002, 0.01):
                for ratio in np.geomspace(1.2, 50.0, 9):
                    seed += 1
                    res, k_true = _fit(law, float(ratio), noise, seed, setup)
                    out.append((law, noise, setup["k_trap"], float(ratio), res, k_true))
    return out


def test_k_lin_pulls_over_108_independent_traces():
    rows = _pulls()
    ok = [r for r in rows if r[4].success]
    pulls = np.array([(r[4].k_lin_pN_per_um - r[5]) / r[4].k_lin_err_pN_per_um for r in ok])
    failed = [(r[0], r[1], r[2], round(r[3], 1), r[4].status) for r in rows if not r[4].success]
    # at most the one trace whose k_lin is 25 trap stiffnesses at 1 % noise may be unresolved
    assert len(failed) <= 1 and all(f[4] == "k_lin_unresolved" for f in failed), failed
    assert len(rows) >= 100 and len(pulls) >= 100
    assert abs(pulls.mean()) < 0.35, pulls.mean()
    assert 0.75 < pulls.std(ddof=1) < 1.25, pulls.std(ddof=1)
    assert np.mean(np.abs(pulls) > 1.96) < 0.1, np.sort(np.abs(pulls))[-10:]
    assert np.max(np.abs(pulls)) < 4.0, np.sort(np.abs(pulls))[-5:]
    # the window is not a few percent of the trace where more data agree
    frac = np.array([r[4].k_lin_window_s / r[4].time_s[-1] for r in ok])
    assert np.median(frac) >= 0.25, np.median(frac)


def test_the_initial_slope_is_not_read_from_a_sliver():
    # the case, from the independent model: a worm-like-chain-like medium in a trap softer than
    # the medium (0.8 k0), 0.2 % noise. Before, this pull gave k_lin from 6.7 % of the trace: 1.30 and
    # 2.44 times the truth with errors of 93 % and 830 % at 5 and 15 k0, and at 26.85 k0 "the initial
    # slope dV/dt = 2 V/s gives no positive k_lin"
    setup = SETUPS[0]
    for ratio in (5.0, 15.0, 26.85):
        t, v, k_true = pull_trace("pole", ratio, noise=0.002, seed=2000, **setup)
        res = fit_trace(t, v, TraceSetup(setup["v_stage"], 1.0, setup["k_trap"]))
        assert res.success, (ratio, res.message)
        b = setup["v_stage"] * res.k_lin_pN_per_um / (setup["k_trap"] + res.k_lin_pN_per_um)
        assert b == pytest.approx(true_slope(k_true, setup["k_trap"], setup["v_stage"]), rel=0.01), ratio
        assert res.k_lin_window_s / t[-1] > 0.2, (ratio, res.k_lin_window_s / t[-1])
        assert abs(res.k_lin_pN_per_um - k_true) < 3 * res.k_lin_err_pN_per_um, (ratio, res.k_lin_pN_per_um, k_true)
        assert res.k_lin_err_pN_per_um / k_true < 0.3, (ratio, res.k_lin_err_pN_per_um / k_true)


def test_k_lin_error_covers_the_convex_side_near_the_stage_speed():
    # k_lin = k beta b / (v - beta b) is convex in b: at k_lin = 40 k_trap, 1 % noise, the upper side
    # k_lin(b + error) - k_lin(b) exceeds the linear error, and the error reported is at least that
    setup = SETUPS[0]
    k, v = setup["k_trap"], setup["v_stage"]
    seen = 0
    for seed in range(3100, 3110):
        t, volts, k_true = pull_trace("exp", 40.0, noise=0.01, seed=seed, **setup)
        res = fit_trace(t, volts, TraceSetup(v, 1.0, k))
        if not res.success:
            assert res.status == "k_lin_unresolved", res.message
            continue
        b, eb = res.slope_V_per_s, res.slope_err_V_per_s
        assert res.k_lin_pN_per_um == pytest.approx(k * b / (v - b), rel=1e-12)
        upper = k * (b + eb) / (v - (b + eb)) - res.k_lin_pN_per_um
        linear = k * v / (v - b) ** 2 * eb
        assert res.k_lin_err_pN_per_um >= upper * (1 - 1e-12) and upper > linear, (seed, upper, linear)
        seen += 1
    assert seen >= 5


@pytest.mark.parametrize("model", ["quadratic", "odd", "polynomial"])
def test_every_model_gives_a_value_or_a_reason_on_stiffening_traces(model):
    setup = SETUPS[1]
    for law in ("exp", "pole"):
        for i, ratio in enumerate((1.2, 4.0, 15.0, 50.0)):
            t, v, k_true = pull_trace(law, ratio, noise=0.002, seed=300 + i, **setup)
            ts = TraceSetup(setup["v_stage"], 1.0, setup["k_trap"])
            res = fit_trace(t, v, ts, model=model)
            if res.success:
                assert abs(res.k_lin_pN_per_um - k_true) < 3.5 * res.k_lin_err_pN_per_um, (model, law, ratio)
            else:   # a reason for this trace, naming the model, never the instrument's constants
                assert res.status == "poor_fit" and model in res.message and "beta" not in res.message, \
                    (model, law, ratio, res.status, res.message)
            fb = fit_trace(t, v, ts, model=model, fallback="spline")
            assert fb.success, (model, law, ratio, fb.status, fb.message)
            assert res.success or any("fallback model 'spline'" in n for n in fb.notes), fb.notes
            assert abs(fb.k_lin_pN_per_um - k_true) < 3.5 * fb.k_lin_err_pN_per_um, (model, law, ratio)
    if model == "quadratic":     # the paper's model cannot follow the remote drag to 60 k0
        t, v, _ = pull_trace("exp", 1.0, noise=0.002, seed=399, **setup)
        res = fit_trace(t, v, TraceSetup(setup["v_stage"], 1.0, setup["k_trap"]), model=model)
        assert res.status == "poor_fit" and "does not describe this trace" in res.message, res.message


def _dataset(tmp_path, *, beta_column: bool, faults: dict, n_remote=4, ratios=(2.0, 4.0, 8.0, 16.0),
             beta_V=1.0):
    setup = SETUPS[1]
    d = tmp_path / "traces"
    d.mkdir()
    rows = {"location_id": [], "role": [], "trace_id": [], "r_um": []}
    seed = 500
    for i in range(n_remote):
        seed += 1
        t, v, _ = pull_trace("exp", 1.0, noise=0.005, seed=seed, **setup, **faults)
        write_csv(d / f"remote_{i}.csv", {"time_s": t, "voltage_V": v})
        rows["location_id"].append(f"remote_{i}"); rows["role"].append("remote")
        rows["trace_id"].append(f"remote_{i}"); rows["r_um"].append(math.nan)
    for i, ratio in enumerate(ratios):
        seed += 1
        t, v, _ = pull_trace("exp", ratio, noise=0.005, seed=seed, **setup, **faults)
        write_csv(d / f"cell_{i}.csv", {"time_s": t, "voltage_V": v})
        rows["location_id"].append(f"cell_{i}"); rows["role"].append("cell")
        rows["trace_id"].append(f"cell_{i}"); rows["r_um"].append(3.0 * (i + 1))
    if beta_column:
        rows["beta_um_per_V"] = [beta_V] * len(rows["role"])
    write_csv(tmp_path / "locations.csv", rows)
    return d, tmp_path / "locations.csv", setup


def test_pipeline_accepts_instrument_traces(tmp_path, capsys):
    traces, loc, setup = _dataset(tmp_path, beta_column=False, faults=FAULTS["all four"])
    rc = main(["infer", "--traces", str(traces), "--locations", str(loc), "--a", "2", "--out",
               str(tmp_path / "out"), "--stage-speed", str(setup["v_stage"]), "--beta", "1",
               "--trap-stiffness", str(setup["k_trap"]), "--no-figures", "--n-boot", "200"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    lines = (tmp_path / "out" / "traces.csv").read_text().splitlines()
    header = lines[0].split(",")
    notes = [line.split(",")[header.index("notes")] for line in lines[1:]]
    status = [line.split(",")[header.index("status")] for line in lines[1:]]
    assert status == ["ok"] * 8, status
    assert all("inverted polarity" in n and "rest before the pull" in n and "rest after the pull" in n
               and "QPD offset" in n for n in notes), notes


@pytest.mark.parametrize("beta_column", [False, True])
def test_when_every_trace_fails_the_message_says_why_and_what_to_check(tmp_path, beta_column):
    # beta 5x too large: the bead would move faster than the stage from the start of every trace
    traces, loc, setup = _dataset(tmp_path, beta_column=beta_column, faults={}, beta_V=5.0)
    defaults = {"v_stage_um_per_s": setup["v_stage"], "k_trap_pN_per_um": setup["k_trap"]}
    if not beta_column:
        defaults["beta_um_per_V"] = 5.0
    locations = read_locations(loc, defaults=defaults)
    with pytest.raises(DataError) as e:
        run_pipeline(locations, read_traces(traces, list(locations["trace_id"])),
                     calibration=Calibration.given(2.0, 0.1))
    msg = str(e.value)
    assert "every trace failed (8 of 8)" in msg and "'remote_0'" in msg and "k_lin_unresolved" in msg, msg
    assert "stage speed" in msg and "check" in msg, msg
    assert "column 'role'" not in msg and "v_stage_um_per_s" not in msg, msg       # not written by the user
    if beta_column:
        assert "the beta_um_per_V column" in msg and "--beta" not in msg, msg
    else:
        assert "--beta" in msg and "beta_um_per_V" not in msg, msg
