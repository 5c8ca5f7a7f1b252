"""Numbers float64 cannot carry, in a law string or a parameter, are refused in one line (exit 2)
before sympy computes them; messages abbreviate long numbers."""

import re
import subprocess
import sys

import pytest
import sympy as sp

from nsim_theory import Law
from nsim_theory.cli import main
from nsim_theory.errors import NsimError, ParseError
from nsim_theory.parsing import X, parse_law_expression

LONG_DIGITS = re.compile(r"\d{40}")

#: laws whose numbers float64 cannot carry, each crashed with a traceback or was misjudged
REFUSED = [
    "x + 1e999999",                      # sympy's printer: integer string conversion limit
    "x + x**2*10**5000",
    "x + 1e4000*x**3",                   # OverflowError inside the lambdified code
    "x + 1e400*x**3",
    "x + 1e-400*x**3",                   # float64 would carry it as 0: another law
    "x + x**3/10**400",
    "x + exp(1000)*x**3",
    "x + exp(-1000)*x**3",
    "x + (2*x)**5000",                   # sympy forms 2**5000
    "x + 1e300*x*1e300*x**2",            # sympy forms 1e600
    "x + 1" + "0" * 5000 + "*x**3",      # an integer Python will not read
    "x + 1." + "0" * 5000 + "1*x**3",    # 5002 significant digits
]

#: laws that never returned: sympy evaluated an integer of 10^8 digits, or of 9^9^9 digits
HANGS = ["x + 10**10**8*x**3", "x + 9**9**9**9*x**3", "x + (2*x)**(10**300)"]


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def _one_short_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err[-3000:]
    assert not LONG_DIGITS.search(lines[0]) and len(lines[0]) < 400, lines[0]
    return lines[0]


@pytest.mark.parametrize("law", REFUSED, ids=lambda s: s[:30])
def test_a_number_float64_cannot_carry_is_one_line_and_status_2(capsys, law):
    code, out, err = run(capsys, "feff", law, "--sigma", "1")
    line = _one_short_line(err)
    assert code == 2 and out == "" and "float64" in line, line
    with pytest.raises(ParseError, match="float64"):
        Law(law)


@pytest.mark.parametrize("law", HANGS)
def test_a_number_that_would_never_finish_is_refused_within_seconds(law):
    proc = subprocess.run([sys.executable, "-m", "nsim_theory", "feff", law, "--sigma", "1"],
                          capture_output=True, text=True, timeout=60)
    line = _one_short_line(proc.stderr)
    assert proc.returncode == 2 and ("float64" in line or "digits" in line), line


@pytest.mark.parametrize("law", ["x + 1e-300*x**3", "x + 1.7e308*x**3", "x + 2**1000*x**3", "x**(10**300) + x",
                                 "x + exp(700)*x**3", "x + (2*x)**1000/2**1000", "x + 0e999999*x**3",
                                 "x + 0.1234567890123456789012345678901234567890*x**3"])
def test_numbers_float64_carries_are_accepted(law):
    expr = parse_law_expression(law)
    assert expr.has(X) and all(abs(float(n)) < 1.8e308 for n in expr.atoms(sp.Number))


def test_a_law_with_a_long_number_says_it_abbreviated(capsys):
    code, _, err = run(capsys, "feff", "x + 1e300", "--sigma", "1")
    line = _one_short_line(err)
    assert code == 2 and "f(0) = 1000...000 (301 digits)" in line, line
    from nsim_theory.errors import abbreviate_numbers
    assert str(NsimError("n = " + "7" * 50)) == "n = 7777...777 (50 digits)"
    assert abbreviate_numbers("0.123456789012345678901234567890") == "0.123456789012345678901234567890"


@pytest.mark.parametrize("value, why", [("1e400", "beyond float64"), ("1e-400", "below float64")])
def test_a_parameter_float64_cannot_carry_is_refused(capsys, value, why):
    code, _, err = run(capsys, "feff", "x + a*x**3", "--param", f"a={value}", "--sigma", "1")
    assert code == 2 and f"--param a: {value} is {why}" in _one_short_line(err), err


def test_a_long_law_string_is_refused():
    with pytest.raises(ParseError, match="characters long"):
        parse_law_expression("x" + " + x**3" * 4000)
