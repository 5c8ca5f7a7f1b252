"""``nsim infer``: every option is used by the chosen mode or refused with one line and exit 2."""

import json

import pytest

from nsim_theory.cli import build_parser, main
from nsim_theory.inference.cli import MODE_OPTIONS

# a value each option accepts (the mode check comes before any file is read)
VALUES = {"traces": "t", "locations": "l", "macro": "m.csv", "a": "2", "a_err": "0.1", "out": "o",
          "example": "table1", "make_synthetic": "d", "law": "cubic", "noise": "0.01", "laws": "cubic",
          "seeds": "1", "points": "2", "workers": "1", "stage_speed": "1", "beta": "1", "trap_stiffness": "1",
          "model": "odd", "fallback_model": "spline", "confidence": "0.9", "n_boot": "10", "calibration_boot": "10", "seed": "1"}
MODE_ARGV = {"analyse": ["--traces", "t", "--locations", "l", "--a", "2", "--out", "o"],
             "example": ["--example", "table1"], "make_synthetic": ["--make-synthetic", "d"],
             "coverage": ["--coverage"]}


def _infer_actions():
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return [a for a in sub.choices["infer"]._actions if a.dest != "help"]


def _argv(action) -> list[str]:
    flag = action.option_strings[0]
    return [flag] if action.nargs == 0 else [flag, VALUES[action.dest]]


def test_every_option_belongs_to_a_mode():
    dests = {a.dest for a in _infer_actions()}
    assert dests == set().union(*MODE_OPTIONS.values())
    assert set(VALUES) | {"coverage", "no_figures", "json"} == dests


CASES = [(mode, a.dest) for mode in MODE_OPTIONS for a in _infer_actions() if a.dest not in MODE_OPTIONS[mode]]


@pytest.mark.parametrize("mode, dest", CASES)
def test_an_option_the_mode_does_not_use_is_refused(capsys, mode, dest):
    action = next(a for a in _infer_actions() if a.dest == dest)
    code = main(["infer", *MODE_ARGV[mode], *_argv(action)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "error:" in err, err
    assert action.option_strings[0] in err or "not allowed" in err


def test_the_issue_example_is_refused(capsys):
    code = main(["infer", "--example", "table1", "--locations", "/nonexistent", "--traces", "/nope",
                 "--a", "-5", "--model", "quadratic"])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err.count("\n") == 1 and "does not apply to --example" in err


@pytest.mark.parametrize("argv", [
    ["--coverage", "--example", "table1"], ["--example", "table1", "--make-synthetic", "d"],
    ["--coverage", "--make-synthetic", "d"],
    ["--traces", "t", "--locations", "l", "--macro", "m", "--a", "2", "--out", "o"],
])
def test_modes_and_calibrations_are_mutually_exclusive(argv):
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args(["infer", *argv])
    assert e.value.code == 2


@pytest.mark.parametrize("argv, match", [
    (["--example", "table1", "--confidence", "1.5"], "confidence"),
    (["--example", "table1", "--n-boot", "-1"], "n-boot"),
    (["--traces", "t", "--locations", "l", "--macro", "m", "--a-err", "1", "--out", "o"], "--a-err needs --a"),
    (["--traces", "t", "--locations", "l", "--a", "-5", "--out", "o"], "--a must be > 0"),
    (["--coverage", "--workers", "0"], "workers"),
])
def test_bad_values_are_one_line(capsys, argv, match):
    assert main(["infer", *argv]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1


def test_seed_and_boot_reach_the_calibration(tmp_path, capsys):
    assert main(["infer", "--make-synthetic", str(tmp_path / "syn"), "--law", "cubic"]) == 0
    capsys.readouterr()
    syn = tmp_path / "syn"
    base = ["infer", "--traces", str(syn / "traces"), "--locations", str(syn / "locations.csv"),
            "--macro", str(syn / "macro.csv"), "--n-boot", "50", "--no-figures", "--json"]
    cals, stresses = [], []
    for seed, boot, law in (("1", "12", []), ("2", "12", []), ("1", "0", ["--law", "cubic"])):
        assert main([*base, "--out", str(tmp_path / f"o{seed}{boot}"), "--seed", seed,
                     "--calibration-boot", boot, *law]) == 0
        out = json.loads(capsys.readouterr().out)
        cals.append(out["calibration"])
        stresses.append(out["stress"])
    assert 10 <= cals[0]["n_boot"] <= 12 and cals[2]["n_boot"] == 0
    assert cals[0]["ln_a_err_boot"] != cals[1]["ln_a_err_boot"]          # the seed is used
    # every location carrying a stress has its regime, its total interval and the two parts
    for st, law in zip(stresses, (False, False, True)):
        assert st["method_source"] == "data"
        ok = [p for p in st["locations"] if p["flag"] == "ok"]
        assert ok and sum(st["regimes"].values()) == len(ok)
        for p in ok:
            assert p["regime"] in ("weak", "crossover", "strong")
            assert p["stress_low_Pa"] <= p["stress_meas_low_Pa"] < p["stress_Pa"] < p["stress_meas_high_Pa"] \
                <= p["stress_high_Pa"]
            assert p["stress_method_low_Pa"] <= p["stress_Pa"] <= p["stress_method_high_Pa"]
            assert (p["a_theory_Pa_per_pN"] is not None) == law and (p["regime_theory"] == p["regime"]) == law
    header = (tmp_path / "o10" / "stress.csv").read_text().splitlines()[0].split(",")
    assert {"regime", "stress_meas_low_Pa", "stress_method_high_Pa", "a_theory_Pa_per_pN"} <= set(header)
