"""``nsim bench``: the suite protocol, the runner's records and pages, every flag."""

import json

import pytest

import nsim_theory.bench as bench
from nsim_theory.bench import Suite
from nsim_theory.cli import main


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def _toy_run(quick):
    return {"quick": quick, "points": [{"method": "a", "group": "g", "seconds": 1e-3, "error": 1e-9},
                                       {"method": "b", "group": "g", "seconds": 1e-2, "error": 0.0}]}


def _toy_render(res, out):
    bench.speed_accuracy_chart(res["points"], out / "toy_speed_accuracy.png", title="toy")
    return "body " + ("quick" if res["quick"] else "full") + "\n\n![chart](toy_speed_accuracy.png)"


@pytest.fixture()
def toy(monkeypatch):
    suites = {"toy": Suite("toy", "Toy suite", _toy_run, _toy_render, "for the tests"),
              "other": Suite("other", "Other suite", lambda q: {"n": 1}, lambda r, o: "other body")}
    monkeypatch.setattr(bench, "suites", lambda: suites)
    return suites


def test_the_installed_suites_are_the_issue_s_six():
    assert set(bench.suites()) >= {"feff", "symbolic", "lattice", "probes", "scenes", "inference"}
    for s in bench.suites().values():
        assert callable(s.run) and callable(s.render) and s.title


def test_a_run_writes_json_page_chart_and_index(toy, tmp_path, capsys):
    code, out, err = run(capsys, "bench", "toy", "--quick", "--out", tmp_path)
    assert code == 0, err
    rec = json.loads((tmp_path / "toy.json").read_text())
    assert rec["suite"] == "toy" and rec["quick"] is True and rec["results"]["quick"] is True
    assert {"cpu", "cores", "versions", "load_average_1_5_15min"} <= set(rec["machine"])
    assert len(rec["load_before"]) == 3 and len(rec["load_after"]) == 3 and rec["wall_s"] >= 0
    assert rec["command"].startswith("nsim bench toy --quick --out")
    page = (tmp_path / "toy.md").read_text()
    assert page.startswith("# Toy suite") and "body quick" in page and "load average" in page
    assert (tmp_path / "toy_speed_accuracy.png").read_bytes()[:4] == b"\x89PNG"
    index = (tmp_path / "index.md").read_text()
    assert "[Toy suite](toy.md)" in index and "quick" in index and "Other suite" not in index
    assert "toy" in out and "total" in out


def test_all_suites_by_default_and_json(toy, tmp_path, capsys):
    code, out, _ = run(capsys, "bench", "--out", tmp_path, "--json")
    assert code == 0
    rep = json.loads(out)
    assert [r["suite"] for r in rep["records"]] == ["toy", "other"]
    assert all(r["quick"] is False for r in rep["records"])
    assert "[Other suite](other.md)" in (tmp_path / "index.md").read_text()


def test_list_and_refusals(toy, tmp_path, capsys):
    code, out, _ = run(capsys, "bench", "--list")
    assert code == 0 and out.splitlines()[0].startswith("toy")
    code, _, err = run(capsys, "bench", "--list", "--quick")
    assert code == 2 and "--list takes no suites" in err
    code, _, err = run(capsys, "bench", "nope", "--out", tmp_path)
    assert code == 2 and "unknown suite(s) nope; installed: toy, other" in err
    (tmp_path / "file").write_text("x")
    code, _, err = run(capsys, "bench", "toy", "--out", tmp_path / "file")
    assert code == 2 and "is not a folder" in err


def test_quick_defaults_to_its_own_folder(toy, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run(capsys, "bench", "toy", "--quick")[0] == 0
    assert (tmp_path / "docs/benchmarks/quick/toy.md").exists()
    assert not (tmp_path / "docs/benchmarks/toy.md").exists()


def test_a_real_suite_quick(tmp_path, capsys):
    """The probes suite end to end at its quick size (a few seconds)."""
    code, _, err = run(capsys, "bench", "probes", "--quick", "--out", tmp_path)
    assert code == 0, err
    res = json.loads((tmp_path / "probes.json").read_text())["results"]
    direct = res["rows"][0]
    assert direct["method"].startswith("direct") and len(res["rows"]) == 4
    assert res["rows"][-1]["max_rel_error"] < 1e-8      # AMG-CG at rtol 1e-10 agrees with LU
    assert (tmp_path / "probes_speed_accuracy.png").exists()


def test_a_failing_suite_does_not_lose_the_others(toy, tmp_path, capsys):
    from nsim_theory.errors import NsimError

    def boom(quick):
        raise NsimError("no convergence")

    toy["bad"] = Suite("bad", "Bad suite", boom, lambda r, o: "")
    code, out, err = run(capsys, "bench", "bad", "toy", "--out", tmp_path)
    assert code == 1 and "bench bad: failed: no convergence" in err and "bad        FAILED" in out
    assert (tmp_path / "toy.md").exists() and not (tmp_path / "bad.md").exists()
    assert "[Toy suite](toy.md)" in (tmp_path / "index.md").read_text()
