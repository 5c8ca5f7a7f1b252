"""``nsim strong``: the strong-regime constants of a user's law, checked against the evaluator."""

import json
import math

import pytest

from nsim_theory.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("law, b", [
    ("x + x**3", 1.0),                      # odd: c = q = 1, F_eff = sigma
    ("exp(3*x) - 1", 1.0),                  # alpha = 1: b = 1 whatever q
    ("x + x**2", None),                     # k_nl constant: no F_eff, but the limits exist
    ("Piecewise((x + x**3, x >= 0), (x/(1 - x), True))", math.sqrt(2)),  # q = 1/2, alpha = 3/2
])
def test_strong_constants_match_the_float64_ratio(capsys, law, b):
    sigmas = ["1e10", "1e14"]
    code, out, err = run(capsys, "strong", law, "--json", *(["--sigma", *sigmas] if b else []))
    assert code == 0, err
    got = json.loads(out)
    assert got["stiffness_diverges"] is True
    if b is None:
        return
    import sympy as sp
    assert float(sp.sympify(got["b"])) == pytest.approx(b, rel=1e-15)
    # the evaluator (root finding on f alone) approaches the derived b: a different route
    ratios = [r["feff_over_sigma"] for r in got["ratio"]]
    assert abs(ratios[1] - b) < abs(ratios[0] - b) + 1e-12
    assert ratios[1] == pytest.approx(b, rel=1e-3)


def test_strong_text_names_every_constant_and_flags_bad_points(capsys):
    code, out, _ = run(capsys, "strong", "exponential", "--sigma", "1e6", "-1")
    assert code == 0
    for label in ("c ", "q ", "alpha", "b ", "A ", "S(k)", "S~(k)"):
        assert label in out
    assert "NSIM infers tensile stress only" in out


def test_sigma_zero_gives_the_limit_of_the_ratio_or_says_it_diverges(capsys):
    code, out, _ = run(capsys, "strong", "x + x**3", "--sigma", "0", "--json")
    assert code == 0 and json.loads(out)["ratio"][0]["feff_over_sigma"] == 1.0    # odd law: F_eff = sigma
    code, out, _ = run(capsys, "strong", "exponential", "--sigma", "0", "nan", "--json")
    zero, nan = json.loads(out)["ratio"]                  # valid JSON: no Infinity, no NaN
    assert zero["feff_over_sigma"] is None and "diverges" in zero["flag"]
    assert nan["feff_over_sigma"] is None and "NaN" in nan["flag"]


def test_bounded_stiffness_has_no_strong_regime(capsys):
    code, out, _ = run(capsys, "strong", "x + tanh(x)", "--json")
    assert code == 0
    got = json.loads(out)
    assert got["stiffness_diverges"] is False and got["b"] == "nan"
    assert any("no strongly nonlinear regime" in n for n in got["notes"])


@pytest.mark.parametrize("argv, match", [
    (("strong", "exponential", "--seconds", "0"), "--seconds must be positive"),
    (("strong", "exponential", "--sigma", "abc"), "--sigma expects numbers"),
    (("strong", "nosuchlaw(x)"), "error"),
    (("strong", "wlc", "--sigma", "1e400"), "beyond float64"),          # was inf, "beyond sup f"
    (("feff", "tan(x)", "--sigma", "1", "1e400"), "--digits N evaluates it exactly"),
    (("feff", "tan(x)", "--sigma", "inf"), "is not a stress: give a finite number"),
    # negative values in every float spelling reach the stress check (argparse read -1e5, -inf
    # and -nan as unknown options: "unrecognized arguments" / "expected at least one argument")
    (("feff", "x + x**3", "--sigma", "1", "-1e5"), "sigma = -1e5: sigma < 0"),
    (("feff", "x + x**3", "--sigma", "-inf"), "--sigma -inf is not a stress"),
    (("feff", "x + x**3", "--sigma", "-NaN"), "sigma is NaN"),
    (("feff", "x + x**3", "--sigma", "-2.5E-3"), "sigma < 0"),
])
def test_strong_bad_input_is_one_line_and_exit_2(capsys, argv, match):
    code, out, err = run(capsys, *argv)
    assert code == 2 and match in err and len(err.strip().splitlines()) == 1
