import json
import subprocess
import sys

import mpmath
import pytest

from nsim_theory.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_verify_json_lists_every_equation(capsys):
    code, out, _ = run(capsys, "verify", "--json")
    assert code == 0
    rows = json.loads(out)
    ids = {r["id"] for r in rows}
    assert {f"si.eq{n}" for n in range(3, 39)} | {"main.eq1"} <= ids
    for r in rows:
        assert {"id", "statement", "verdict", "correct_form", "evidence", "checks"} <= set(r)
        assert {c["kind"] for c in r["checks"]} == {"symbolic", "numeric"}
        for c in r["checks"]:
            assert set(c) == {"kind", "method", "value", "passed", "form"} and isinstance(c["passed"], bool)


def test_feff_digits_agrees_with_independent_root_finding(capsys):
    code, out, _ = run(capsys, "feff", "exponential", "--param", "mu=50", "--sigma", "1e-6", "1", "1e4",
                       "--digits", "30", "--json")
    assert code == 0
    rows = json.loads(out)
    with mpmath.workdps(50):
        for row in rows:
            s = mpmath.mpf(row["sigma"])
            g = mpmath.findroot(lambda g: mpmath.expm1(50 * g) - s, mpmath.log1p(s) / 50)
            k = 50 * mpmath.exp(50 * g)
            x = mpmath.findroot(lambda x: 50 * mpmath.cosh(50 * x) - k, mpmath.acosh(k / 50) / 50)
            ref = mpmath.sinh(50 * x)
            assert abs(mpmath.mpf(row["feff"]) - ref) / ref < mpmath.mpf("1e-25")
            assert set(row) >= {"sigma", "feff", "k_lin", "x_eff"}


def test_series_general_json(capsys):
    code, out, _ = run(capsys, "series", "general", "--order", "3/2", "--json")
    assert code == 0
    assert json.loads(out)[0] == {"power": "1/2", "coefficient": "sqrt(a2)/sqrt(a3)"}


@pytest.mark.parametrize("argv, match", [
    (["feff", "x + x**2", "--sigma", "1", "--digits", "20"], "linear"),
    (["feff", "x - x**3", "--sigma", "1", "--digits", "20"], "not increasing"),
    (["feff", "x + 1", "--sigma", "1", "--digits", "20"], r"f\(0\)"),
    (["feff", "exponential", "--sigma", "-1", "--digits", "20"], ">= 0"),
    (["feff", "x/(1 + x) + x**3", "--sigma", "1e9", "--digits", "20", "--domain", "-0.5,10"], "beyond"),
    (["feff", "tan(x)", "--sigma", "1", "--domain", "-1,2"], "pole"),
    (["feff", "tan(x)", "--sigma", "1", "--domain", "1,2"], "interior"),
    (["feff", "tan(x)", "--sigma", "1", "--domain", "abc"], "LO,HI"),
    (["series", "general", "--order", "2", "--domain", "-1,1"], "does not apply"),
    (["feff", "x +", "--sigma", "1", "--digits", "20"], "malformed"),
    (["feff", "tan", "--sigma", "1"], "write it applied, e.g. 'tan\\(x\\)'"),
    (["feff", "__import__('os').system('true')", "--sigma", "1", "--digits", "20"], "not an allowed"),
    (["feff", "exponential", "--param", "mu", "--sigma", "1", "--digits", "5"], "NAME=VALUE"),
    (["series", "exponential", "--order", "abc"], "rational"),
    (["verify", "--id", "si.eq99"], "unknown claim"),
])
def test_bad_input_is_a_clear_error_and_exit_2(capsys, argv, match):
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert "error:" in err and __import__("re").search(match, err), err


def test_installed_command_prints_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "nsim_theory", "feff", "x + x**2", "--sigma", "1",
                           "--digits", "10"], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "linear" in proc.stderr


def test_report_writes_the_derivation_documents(tmp_path, capsys, monkeypatch, all_verdicts):
    # the verdicts are the session's (tests/test_claims.py checks them); the report writes them
    monkeypatch.setattr("nsim_theory.claims.verify", lambda: list(all_verdicts))
    code, out, _ = run(capsys, "report", "--out", str(tmp_path))
    assert code == 0
    text = (tmp_path / "claims.md").read_text()
    assert "si.eq38" in text and "corrected" in text
    png = (tmp_path / "feff_ratio.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


@pytest.mark.parametrize("argv, want", [
    # the issue's examples: a law typed with a pole gets its natural domain
    (["feff", "tan(x)", "--sigma", "1", "--json"], {"feff": 1.0, "x_eff": 0.7853981633974483}),
    (["feff", "x*Abs(x) + x", "--sigma", "1", "--json"], {"feff": 1.0}),
    (["feff", "cubic", "--sigma", "1e-40", "--digits", "25", "--json"], {"feff": 1e-40}),
    (["feff", "x + x**3", "--sigma", "1e-60", "--digits", "25", "--json"], {"feff": 1e-60}),
    (["feff", "tan(x)", "--sigma", "1", "--domain", "-1,1.2", "--json"], {"feff": 1.0}),
    # tan is odd, so F_eff = sigma, also beyond tan(1.5707963267948966) = 1.633e16 (x_eff -> pi/2)
    (["feff", "tan(x)", "--sigma", "1e12", "1e17", "--json"], {"feff": 1e12}),
    (["feff", "tan(x)", "--sigma", "1e17", "--json"], {"feff": 1e17}),
    (["feff", "tan(x)", "--sigma", "1e17", "--digits", "20", "--json"], {"feff": 1e17}),
    # the float64 edge kernels of this pole cancel (error estimate 6e-4): printed 707106579961.5239
    (["feff", "x + tan(exp(x) - 1)", "--sigma", "1e12", "--json"], {"feff": 707106781187.13401}),
])
def test_issue_examples_give_the_right_answer(capsys, argv, want):
    code, out, _ = run(capsys, *argv)
    assert code == 0
    row = json.loads(out)[0]
    for k, v in want.items():
        assert abs(float(row[k]) / v - 1) < 1e-15, (k, row[k], v)


def test_series_of_the_typed_worm_like_chain(capsys):
    code, out, _ = run(capsys, "series", "1/(4*(1 - x)**2) - 1/4 + x", "--order", "4", "--json")
    assert code == 0
    _, ref, _ = run(capsys, "series", "wlc", "--order", "4", "--json")
    assert json.loads(out) == json.loads(ref)


def test_output_piped_into_a_reader_that_stops_early_ends_quietly():
    """`nsim ... --json | head -1`: exit 141 (stdout closed), no BrokenPipeError traceback."""
    sigmas = [str(i) for i in range(1, 4001)]          # ~400 kB of JSON, far beyond a pipe buffer
    proc = subprocess.Popen([sys.executable, "-m", "nsim_theory", "feff", "exponential", "--sigma", *sigmas,
                             "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.read(1) == b"["
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141 and "Traceback" not in err and "Exception" not in err, err


@pytest.mark.parametrize("argv, code", [
    (["--help"], 0), (["verify", "--help"], 0), ([], 2), (["no-such-command"], 2),
    (["feff", "exponential"], 2), (["feff", "exponential", "--sigma", "1", "--digits", "x"], 2),
    (["laws", "--json"], 0),
])
def test_exit_codes_as_documented(capsys, argv, code):
    assert main(argv) == code
    err = capsys.readouterr().err
    if code == 2 and argv:
        assert err.count("\n") == 1 and "error:" in err, err


def test_feff_names_the_first_stress_it_cannot_use_and_counts_the_rest(capsys):
    """One line for the CLI user: the stress as typed, the reason, how many more; no library-only hint."""
    code = main(["feff", "x + x**3/(1+x**2)", "--sigma", "0.5", "2", "5"])   # k_nl rises to 2.125, falls to 2
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "sigma = 2:" in err and "more than one displacement" in err and "1 more of the 3" in err
    assert "errors=" not in err
