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


#: sympy expressions handed to Law directly (no string, so no parser): the same numbers the parser refuses
SYMPY_REFUSED = [
    X + sp.Integer(10)**5000 * X**3,                 # more digits than Python prints (4300)
    X + sp.Float("1e400") * X**3,                    # beyond float64: the compiled f would overflow
    X + sp.Rational(1, 10**400) * X**3,              # float64 would carry it as 0
    X + sp.Float("1e-400") * X**3,
]


@pytest.mark.parametrize("expr", SYMPY_REFUSED, ids=range(len(SYMPY_REFUSED)))
def test_a_sympy_expression_float64_cannot_carry_is_refused_like_a_string(expr):
    with pytest.raises(ParseError, match="float64") as info:
        Law(expr)
    assert "\n" not in str(info.value) and not LONG_DIGITS.search(str(info.value)), str(info.value)


#: parameter values float64 cannot carry: as text, as an int, as a subnormal float, as a sympy number
PARAM_REFUSED = [("1e400", "beyond float64"), ("1e-400", "below float64"), (10**5000, "beyond float64"),
                 (5e-324, "below float64"), (sp.Integer(10)**400, "beyond float64"),
                 ("1" + "0" * 5000, "significant digits|beyond")]


@pytest.mark.parametrize("value, why", PARAM_REFUSED, ids=range(len(PARAM_REFUSED)))
def test_a_parameter_value_float64_cannot_carry_is_refused(value, why):
    from nsim_theory.errors import LawError
    with pytest.raises(LawError, match=f"parameter a.*({why})") as info:
        Law("exp(a*x) - 1", a=value)
    assert "\n" not in str(info.value) and not LONG_DIGITS.search(str(info.value)), str(info.value)


@pytest.mark.parametrize("value", ["1e-300", "1.7e308", 2**1000, "1/3", sp.Rational(1, 7), 1e-307])
def test_parameter_values_float64_carries_are_accepted(value):
    law = Law("x + a*x**3", a=value)
    assert law.params["a"] == float(sp.Rational(str(value)) if isinstance(value, str) else value)


def test_a_parameter_value_that_is_not_a_number_is_a_law_error():
    from nsim_theory.errors import LawError
    for value in ("abc", "1/0", "10**400"):
        with pytest.raises(LawError, match="parameter a"):
            Law("exp(a*x) - 1", a=value)


#: Law(...) calls that would not return if unchecked: sympy would evaluate 10^(10^8) (the expression
#: is built unevaluated, since sympy's Mul would evaluate it), Fraction would form the integer of the text
NEVER_FINISHED = """
import sympy as sp
from nsim_theory import Law
from nsim_theory.parsing import X
huge = sp.Add(X, sp.Mul(sp.Pow(10, 10**8, evaluate=False), X**3, evaluate=False), evaluate=False)
for expr, params in [(huge, {}), ("exp(a*x) - 1", {"a": "-1e999999999"}), ("exp(a*x) - 1", {"a": "1/1e999999999"})]:
    try:
        Law(expr, **params)
    except Exception as exc:
        print(type(exc).__name__, "|", exc)
"""


def test_a_sympy_expression_or_value_that_would_never_finish_is_refused_within_seconds():
    proc = subprocess.run([sys.executable, "-c", NEVER_FINISHED], capture_output=True, text=True, timeout=60)
    lines = proc.stdout.strip().splitlines()
    assert proc.returncode == 0 and len(lines) == 3, proc.stdout + proc.stderr[-2000:]
    assert lines[0].startswith("ParseError | the expression holds the power 10**100000000, beyond float64"), lines
    assert all(line.startswith("LawError | parameter a: ") and "1e999999999 is beyond float64" in line
               for line in lines[1:]), lines
