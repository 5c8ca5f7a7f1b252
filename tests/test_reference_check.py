"""``nsim reference check`` against candidates that are wrong in ways a loose checker lets pass:
tolerances of the other kind, entries the reference does not have, other error classes, strings
that cannot be parsed or would never finish evaluating."""

import copy
import json
import subprocess
import sys

import pytest

from nsim_theory.cli import main
from nsim_theory.reference import check, load


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def ref():
    return load()


def _only(ref, cid):
    """A reference and a candidate (a deep copy) holding the one case ``cid``."""
    case = next(c for c in ref["cases"] if c["id"] == cid)
    doc = {"format": "nsim-reference", "version": 1, "cases": [case]}
    return doc, copy.deepcopy(doc)


def _failures(report):
    return [line for r in report.failed for line in r.failures]


# ----------------------------------------------------------------------------- tolerances
def test_rtol_replaces_relative_tolerances_only_and_a_stress_error_is_absolute(ref, tmp_path, capsys):
    reference, cand = _only(ref, "lattice/contracted-buckling")
    case = cand["cases"][0]
    allowed = case["tolerance"]["local_stress"]["abs"]
    case["outputs"]["local_stress"][0]["stress"][0][0] += 5e-7
    path = tmp_path / "cand.json"
    path.write_text(json.dumps(cand))
    code, out, _ = run(capsys, "reference", "check", path, "--rtol", "1e-3")
    assert code == 1, out
    line = next(x for x in out.splitlines() if x.startswith("FAIL"))
    assert "local_stress[0][0] at node 47" in line
    assert f"error 5.00e-07 (absolute) > tolerance {allowed:.2g}" in line, line
    assert check(cand, reference, atol=1e-6).success
    assert not check(cand, reference, rtol=1.0).success


def test_a_pass_reports_an_absolute_error_against_the_absolute_tolerance(ref):
    reference, cand = _only(ref, "lattice/contracted-buckling")
    for s in cand["cases"][0]["outputs"]["local_stress"]:
        s["stress"][1][1] += 2e-7                    # within abs 2.41e-7, the worst value of the case
    result = check(cand, reference).results[0]
    assert result.status == "pass" and result.measure == "absolute"
    assert abs(result.error - 2e-7) < 1e-9 and result.tolerance == cand["cases"][0]["tolerance"]["local_stress"]["abs"]
    assert "max absolute error 2.00e-07" in result.line() and "tolerance 2.4e-07" in result.line()


# ----------------------------------------------------------------------------- entries the reference lacks
def test_k_lin_along_another_direction_is_a_mismatch(ref):
    reference, cand = _only(ref, "lattice/contracted-buckling")
    k = cand["cases"][0]["outputs"]["k_lin"][1]
    k["direction"] = [-v for v in k["direction"][::-1]]
    fails = _failures(check(cand, reference))
    assert fails == [f"k_lin at node {k['node']}: the candidate's direction {k['direction']} is not the "
                     f"reference's {reference['cases'][0]['outputs']['k_lin'][1]['direction']}"], fails


def test_k_lin_at_a_wrong_node_and_an_extra_entry_fail(ref):
    reference, cand = _only(ref, "lattice/contracted-buckling")
    ks = cand["cases"][0]["outputs"]["k_lin"]
    node = ks[0]["node"]
    ks[0]["node"] = 12345
    fails = _failures(check(cand, reference))
    assert f"k_lin at node {node}: missing from the candidate" in fails
    assert any(f.startswith("the candidate has k_lin at node 12345 ") and "does not list" in f for f in fails), fails
    _, cand = _only(ref, "lattice/contracted-buckling")
    cand["cases"][0]["outputs"]["k_lin"].append({**cand["cases"][0]["outputs"]["k_lin"][2]})
    fails = _failures(check(cand, reference))
    assert len(fails) == 1 and "lists once, along another direction" in fails[0], fails
    _, cand = _only(ref, "lattice/contracted-buckling")
    stress = cand["cases"][0]["outputs"]["local_stress"]
    stress.append({**stress[0], "node": 3})
    assert _failures(check(cand, reference)) == [
        "the candidate has local_stress at node 3, which the reference does not list"]


def test_a_stress_the_reference_lacks_fails(ref):
    reference, cand = _only(ref, "feff/exponential")
    cand["cases"][0]["points"].append({**cand["cases"][0]["points"][0], "sigma": "7"})
    assert _failures(check(cand, reference)) == ["the candidate has a point at sigma=7, which the reference lacks"]
    _, cand = _only(ref, "feff/exponential")
    cand["cases"][0]["points"].append(dict(cand["cases"][0]["points"][3]))
    fails = _failures(check(cand, reference))
    assert fails == [f"sigma={cand['cases'][0]['points'][3]['sigma']} appears more than once in the candidate"]


# ----------------------------------------------------------------------------- error classes
def test_the_error_class_is_compared(ref):
    reference, cand = _only(ref, "feff/linear")
    point = cand["cases"][0]["points"][4]
    point["error"] = "DomainError"
    fails = _failures(check(cand, reference))
    assert fails == [f"sigma={point['sigma']}: the candidate reports DomainError where the reference has "
                     "NotInvertibleError"], fails
    reference, cand = _only(ref, "series/linear")
    cand["cases"][0]["error"] = "DomainError"
    assert _failures(check(cand, reference)) == [
        "the series: the candidate reports DomainError where the reference has NotInvertibleError"]


def test_a_point_with_both_error_and_values_gets_the_reason(ref, tmp_path, capsys):
    _, cand = _only(ref, "feff/exponential")
    cand["cases"][0]["points"][2]["error"] = "DomainError"
    path = tmp_path / "cand.json"
    path.write_text(json.dumps(cand))
    code, out, err = run(capsys, "reference", "check", path)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert err.strip().endswith("cases[0].points[2]: carries both the fields 'feff', 'k_lin', 'x_eff' and "
                                "'error': give one or the other, not both"), err
    del cand["cases"][0]["points"][2]["feff"]
    del cand["cases"][0]["points"][2]["error"]
    path.write_text(json.dumps(cand))
    code, _, err = run(capsys, "reference", "check", path)
    assert code == 2 and "carries neither the fields 'feff', 'k_lin', 'x_eff' nor 'error' (it lacks 'feff')" in err


# ----------------------------------------------------------------------------- exact strings
@pytest.mark.parametrize("text", ["sqrt(3)/", "__import__('os')", "x +* 2"])
def test_an_unparsable_exact_string_is_reported_as_such(ref, text):
    reference, cand = _only(ref, "series/wlc")
    cand["cases"][0]["terms"][0]["coefficient"] = text
    fails = _failures(check(cand, reference))
    assert len(fails) == 1 and fails[0].startswith(f"coefficient of sigma^(1/2) = {text} cannot be parsed: "), fails


@pytest.mark.parametrize("text", ["9**9**9**9", "10**10**8", "(2*a2)**(10**300)", "exp(exp(exp(100)))"])
def test_a_huge_exact_string_is_refused_within_seconds(ref, tmp_path, text):
    _, cand = _only(ref, "series/wlc")
    cand["cases"][0]["terms"][0]["coefficient"] = text
    path = tmp_path / "cand.json"
    path.write_text(json.dumps(cand))
    proc = subprocess.run([sys.executable, "-m", "nsim_theory", "reference", "check", str(path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1, proc.stderr[-2000:]
    line = next(x for x in proc.stdout.splitlines() if x.startswith("FAIL"))
    assert "cannot be parsed" in line and "float64" in line and len(line) < 400, line
