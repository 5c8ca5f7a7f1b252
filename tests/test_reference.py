"""Reference data: schema, shipped file, export/check CLI, freshness, independent cross-checks."""

import copy
import json

import jsonschema
import mpmath
import numpy as np
import pytest
import sympy as sp

from nsim_theory.cli import main
from nsim_theory.errors import NsimError
from nsim_theory.reference import FILE_NAME, SCHEMA_FILE, ReferenceFormatError, check, load, schema, validate
from nsim_theory.reference import theory
from nsim_theory.reference.theory import law_from_spec
from nsim_theory import CATALOG, Law
from nsim_theory.symbolic import strong_regime


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def ref():
    return load()


def _case(doc, cid):
    return next(c for c in doc["cases"] if c["id"] == cid)


def _doc(*cases):
    return {"format": "nsim-reference", "version": 1, "cases": list(cases)}


# ----------------------------------------------------------------------------- the shipped data
def test_schema_is_valid_and_the_shipped_file_follows_it(ref):
    jsonschema.Draft202012Validator.check_schema(schema())
    kinds = {c["kind"] for c in ref["cases"]}
    assert kinds == {"feff", "series", "strong", "lattice"}


def test_every_catalog_law_and_the_hard_laws_are_covered_over_the_whole_grid(ref):
    from nsim_theory import CATALOG
    names = set(CATALOG) | {h[0] for h in theory.HARD_LAWS}
    for kind in ("feff", "series", "strong"):
        assert {c["id"].split("/", 1)[1] for c in ref["cases"] if c["kind"] == kind} >= names
    for c in ref["cases"]:
        if c["kind"] == "feff":
            sig = [float(p["sigma"]) for p in c["points"]]
            assert sig[0] == 1e-12 and sig[-1] == 1e8 and len(sig) == 41
            assert c["verified"]["max_relative_difference"] < theory.AGREEMENT
            for p in c["points"]:
                if "feff" in p:   # 30 significant digits, as strings
                    assert len(p["feff"].split("e")[0].replace(".", "").lstrip("-0")) >= 30
    assert _case(ref, "feff/linear")["points"][0]["error"] == "NotInvertibleError"


def test_shipped_values_match_a_fresh_computation_on_a_subset(ref):
    """Stale data fails here: the exact route recomputed, compared to 28 digits."""
    picks = {"feff/exponential": ("1e-12", "1e0", "1e8"), "feff/a2_zero": ("1e-12", "3e-7"),
             "feff/wlc": ("3e5",), "feff/pole": ("1e-1",)}
    cases = []
    for cid, sigmas in picks.items():
        case = copy.deepcopy(_case(ref, cid))
        case["points"] = [p for p in case["points"] if p["sigma"] in sigmas]
        cases.append(case)
    cases += [_case(ref, i) for i in ("series/wlc", "series/a3_zero", "strong/wlc", "strong/kink")]
    fresh = [theory.compute(c) for c in cases]
    report = check(_doc(*fresh), _doc(*cases), rtol=1e-28)
    assert report.success, [r.line() for r in report.failed]
    assert len(report.passed) == len(cases)


def test_the_float64_evaluator_passes_the_reference(ref):
    """An independent implementation of the chain (vectorised float64) meets every tolerance."""
    from nsim_theory.numeric import evaluate
    cand = copy.deepcopy(ref)
    cand["cases"] = [c for c in cand["cases"] if c["kind"] == "feff"]
    for c in cand["cases"]:
        law = law_from_spec(c["law"])
        r = evaluate(law, np.array([float(p["sigma"]) for p in c["points"]]), errors="flag")
        for i, p in enumerate(c["points"]):
            if "feff" in p:
                p.update(feff=float(r.feff[i]), k_lin=float(r.k_lin[i]), x_eff=float(r.x_eff[i]))
    report = check(cand, ref)
    assert report.success, [r.line() for r in report.failed]
    assert all(r.error < 1e-13 for r in report.passed if r.error is not None)


def test_series_coefficients_agree_with_the_exact_values_at_small_stress(ref):
    """The exact series against the 30-digit chain: the remainder shrinks like the next power."""
    checked = 0
    for c in ref["cases"]:
        if c["kind"] != "series" or "terms" not in c or c["law"]["expression"] == "general":
            continue
        feff = {p["sigma"]: p for p in _case(ref, "feff/" + c["id"].split("/")[1])["points"]}
        powers = [sp.Rational(t["power"]) for t in c["terms"]]
        rel = {}
        for s in ("1e-8", "1e-6"):
            with mpmath.workdps(40):
                total = sum(mpmath.mpf(str(sp.N(sp.sympify(t["coefficient"]), 40))) *
                            mpmath.mpf(s) ** mpmath.mpf(str(sp.N(p, 40))) for t, p in zip(c["terms"], powers))
                exact = mpmath.mpf(feff[s]["feff"])
                rel[s] = abs(total - exact) / exact
        if rel["1e-6"] < 1e-27:          # the series is exact (an odd law: F_eff = sigma)
            continue
        step = min(b - a for a, b in zip(powers, powers[1:]))
        expected = float(powers[-1] + step - powers[0])   # relative remainder ~ sigma^expected
        slope = float(mpmath.log(rel["1e-6"] / rel["1e-8"]) / mpmath.log(100))
        assert abs(slope - expected) < 0.05, (c["id"], slope, expected)
        checked += 1
    assert checked >= 10


def test_strong_limits_agree_with_the_exact_ratio_at_large_stress(ref):
    for c in ref["cases"]:
        if c["kind"] != "strong" or "values" not in c:
            continue
        b = sp.sympify(c["values"]["b"])
        if not b.is_finite:
            continue
        pts = _case(ref, "feff/" + c["id"].split("/")[1])["points"]
        last = pts[-1]
        if "feff" not in last:
            continue
        ratio = float(mpmath.mpf(last["feff"]) / mpmath.mpf(last["sigma"]))
        # a slowly varying factor in S (issue 12: log_stiffening) approaches b only like 1 - c/log sigma
        # (docs/strong_regime.md: within 1 % from 1e60), so at 1e8 it is only on its way there
        name = c["id"].split("/")[1]
        slow = name in CATALOG and strong_regime(Law(name)).power_law is False
        tol = 0.1 if slow else 5e-3
        assert abs(ratio - float(b)) / float(b) < tol, (c["id"], ratio, float(b))
        assert not slow or ratio < float(b)


def test_generation_refuses_values_the_independent_route_does_not_confirm(monkeypatch):
    real = theory.independent_chain

    def off(law, sigma, digits=theory.DIGITS):
        out = real(law, sigma, digits)
        out["feff"] = out["feff"] * (1 + mpmath.mpf("1e-20"))
        return out

    monkeypatch.setattr(theory, "independent_chain", off)
    with pytest.raises(NsimError, match="feff of the exact route and the independent route differ"):
        theory.feff_case("exponential", law_from_spec(_case(load(), "feff/exponential")["law"]), sigmas=["1e0"])


def test_independent_route_agrees_with_a_hand_derived_closed_form():
    """exp(50x) - 1 has F_eff = sqrt(sigma (sigma + 2)) (SI Eq. 10's check)."""
    law = law_from_spec({"expression": "exp(50*x) - 1", "domain": ["-inf", "inf"]})
    for s in ("1e-12", "1e0", "1e8"):
        out = theory.independent_chain(law, s)
        with mpmath.workdps(60):
            exact = mpmath.sqrt(mpmath.mpf(s) * (mpmath.mpf(s) + 2))
            assert abs(out["feff"] - exact) / exact < mpmath.mpf("1e-40")


# ----------------------------------------------------------------------------- CLI
@pytest.fixture()
def exported(tmp_path, capsys):
    code, out, _ = run(capsys, "reference", "export", tmp_path)
    assert code == 0 and FILE_NAME in out
    assert json.loads((tmp_path / SCHEMA_FILE).read_text()) == schema()
    return tmp_path / FILE_NAME


def test_check_passes_on_the_shipped_reference(exported, capsys):
    code, out, err = run(capsys, "reference", "check", exported)
    assert code == 0, out + err
    lines = out.strip().splitlines()
    n = len(load()["cases"])
    assert sum(line.startswith("PASS ") for line in lines) == n
    assert lines[-1] == f"{n} passed, 0 failed, 0 skipped"


def test_check_fails_on_one_value_perturbed_beyond_its_tolerance_and_names_it(exported, tmp_path, capsys):
    doc = json.loads(exported.read_text())
    point = next(p for p in _case(doc, "feff/exponential")["points"] if p["sigma"] == "1e-3")
    point["feff"] = str(mpmath.mpf(point["feff"]) * (1 + mpmath.mpf("1e-10")))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    code, out, _ = run(capsys, "reference", "check", bad)
    assert code == 1
    fails = [line for line in out.splitlines() if line.startswith("FAIL")]
    assert len(fails) == 1
    assert fails[0].startswith("FAIL feff/exponential: feff at sigma=1e-3 = ")
    assert "error 1.00e-10 (relative) > tolerance 1e-12" in fails[0]
    # within tolerance passes; --rtol tightens it
    point["feff"] = str(mpmath.mpf(point["feff"]) / (1 + mpmath.mpf("1e-10")) * (1 + mpmath.mpf("1e-14")))
    bad.write_text(json.dumps(doc))
    assert run(capsys, "reference", "check", bad)[0] == 0
    code, out, _ = run(capsys, "reference", "check", bad, "--rtol", "1e-15", "--failures-only")
    assert code == 1 and out.startswith("FAIL feff/exponential: feff at sigma=1e-3") and "PASS" not in out


def test_check_a_lattice_value_perturbed(exported, tmp_path, capsys):
    doc = json.loads(exported.read_text())
    case = _case(doc, "lattice/contracted-buckling")
    case["outputs"]["k_lin"][1]["k"] *= 1 + 1e-4
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    code, out, _ = run(capsys, "reference", "check", bad, "--json")
    assert code == 1
    rep = json.loads(out)
    failed = [c for c in rep["cases"] if c["status"] == "fail"]
    assert [c["id"] for c in failed] == ["lattice/contracted-buckling"]
    assert failed[0]["failures"][0].startswith(f"k_lin at node {case['outputs']['k_lin'][1]['node']} = ")


@pytest.mark.parametrize("mutate, message", [
    (lambda d: "{not json", "not JSON: Expecting property name enclosed in double quotes at line 1 column 2"),
    (lambda d: json.dumps({**d, "format": "other"}), "format: 'nsim-reference' was expected"),
    (lambda d: json.dumps({k: v for k, v in d.items() if k != "cases"}), "'cases' is a required property"),
])
def test_a_malformed_file_gets_one_line_naming_what_is_wrong(exported, tmp_path, capsys, mutate, message):
    bad = tmp_path / "bad.json"
    bad.write_text(mutate(json.loads(exported.read_text())))
    code, out, err = run(capsys, "reference", "check", bad)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and message in err, err


def test_a_malformed_value_is_located(exported, tmp_path, capsys):
    doc = json.loads(exported.read_text())
    i = next(i for i, c in enumerate(doc["cases"]) if c["id"] == "feff/wlc")
    doc["cases"][i]["points"][4]["feff"] = "twelve"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    code, _, err = run(capsys, "reference", "check", bad)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"cases[{i}].points[4]" in err
    doc["cases"][i]["points"][4]["feff"] = "1.0"
    doc["cases"].append(copy.deepcopy(doc["cases"][i]))
    bad.write_text(json.dumps(doc))
    code, _, err = run(capsys, "reference", "check", bad)
    assert code == 2 and "duplicate case id 'feff/wlc'" in err


def test_partial_and_foreign_candidates(exported, tmp_path, capsys):
    doc = json.loads(exported.read_text())
    doc["cases"] = [_case(doc, "series/wlc"), _case(doc, "strong/pole")]
    part = tmp_path / "part.json"
    part.write_text(json.dumps(doc))
    code, out, _ = run(capsys, "reference", "check", part, "--reference", exported)
    assert code == 0 and out.strip().endswith(f"2 passed, 0 failed, {len(load()['cases']) - 2} skipped")
    doc["cases"] = [{**_case(doc, "series/wlc"), "id": "series/mine"}]
    part.write_text(json.dumps(doc))
    code, out, _ = run(capsys, "reference", "check", part)
    assert code == 1 and "FAIL series/mine: no such case in the reference" in out
    doc["cases"] = []
    part.write_text(json.dumps(doc))
    code, out, _ = run(capsys, "reference", "check", part)
    assert code == 1 and "no case of the reference is in the file" in out


def test_exact_strings_compare_as_values():
    ref = _doc(_case(load(), "series/wlc"))
    cand = copy.deepcopy(ref)
    cand["cases"][0]["terms"][0]["coefficient"] = "sqrt(3)*(1/2)"       # same value, other spelling
    assert check(cand, ref).success
    cand["cases"][0]["terms"][0]["coefficient"] = "0.8660254037844386"  # float64 of sqrt(3)/2
    assert not check(cand, ref).success
    assert check(cand, ref, rtol=1e-15).success
    cand["cases"][0]["terms"][0]["coefficient"] = "__import__('os')"
    rep = check(cand, ref)
    assert not rep.success and "cannot be parsed" in rep.failed[0].failures[0]


def test_flag_conflicts_and_bad_values_are_refused(exported, capsys):
    code, _, err = run(capsys, "reference", "check", exported, "--json", "--failures-only")
    assert code == 2 and "exclusive" in err
    code, _, err = run(capsys, "reference", "check", exported, "--rtol", "-1")
    assert code == 2 and "--rtol must be >= 0" in err
    code, _, err = run(capsys, "reference", "check", exported.parent / "missing.json")
    assert code == 2 and "cannot read" in err


def test_generate_quick_writes_a_valid_document(tmp_path, capsys, monkeypatch):
    from nsim_theory import Law
    monkeypatch.setattr(theory, "reference_laws", lambda: [("linear", Law("linear"), ""),
                                                           ("wlc", Law("wlc"), "")])
    out = tmp_path / "ref.json"
    code, text, _ = run(capsys, "reference", "generate", "--out", out, "--provider", "theory", "--quick")
    assert code == 0 and "cases" in text
    doc = validate(json.loads(out.read_text()))
    assert doc["generator"]["quick"] is True and doc["generator"]["providers"] == ["theory"]
    assert [c["id"] for c in doc["cases"]] == ["feff/linear", "feff/wlc", "series/general", "series/linear",
                                               "series/wlc", "strong/linear", "strong/wlc"]
    assert len(doc["cases"][1]["points"]) == len(theory.SIGMAS[::3])
    code, _, err = run(capsys, "reference", "generate", "--out", out, "--provider", "nope")
    assert code == 2 and "unknown reference provider" in err
    with pytest.raises(ReferenceFormatError):
        validate({"format": "nsim-reference", "version": 2, "cases": []})
