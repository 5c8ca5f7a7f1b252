"""The lattice bench suite's cases: the linear-spring variant and the recorded cost."""

import pytest

from lattice.bench import suites as bench
from lattice.scenes import pinned_sphere


def test_linear_case_runs_the_given_law_and_records_cost():
    row = bench.run_case("pinned-sphere", 12.0, contraction=0.1, baseline=False, law="50*x")
    assert row["params"]["law"] == "50*x" and row["newton"]["success"]
    assert row["newton"]["relative_residual"] <= 1e-8
    assert row["newton"]["cpu_s"] >= 0 and row["newton"]["peak_rss_mb"] > 0
    # the same scene solved directly with linear springs: same energy (a different route: the scene function)
    direct = pinned_sphere(12.0, 0.1, probes=0, law="50*x")
    assert row["newton"]["max_bond_force"] == pytest.approx(direct.solve.result.max_bond_force, rel=1e-6)


def test_law_only_for_the_pinned_sphere():
    with pytest.raises(ValueError):
        bench.run_case("homogeneous-prestrain", 6.0, baseline=False, law="50*x")


def test_large_radii_only_in_the_full_run(monkeypatch):
    """The cases each run asks for, recorded by a stand-in for run_case (nothing is solved)."""
    asked = []

    def run_case(scene, radius, **options):
        asked.append((scene, radius, options.get("law"), options.get("baseline")))
        return {"scene": scene, "radius": radius, "params": {}, "newton": {"success": False}}
    monkeypatch.setattr(bench, "run_case", run_case)
    monkeypatch.setattr(bench, "malloc_policy", lambda: "not changed by the test")
    quick = bench.run_lattice(quick=True)
    assert max(case[1] for case in asked) == 10.0 and len(asked) == len(quick["cases"]) == 4
    asked.clear()
    bench.run_lattice(quick=False)
    large = [case for case in asked if case[1] in bench.LARGE_RADII]
    assert bench.LARGE_RADII == (40.0, 55.0)
    assert sorted(large, key=str) == sorted((("pinned-sphere", r, law, False) for r in (40.0, 55.0)
                                             for law in (None, "50*x")), key=str)
    assert max(case[1] for case in asked if case not in large) == 25.5
    assert bench.TARGETS[("pinned-sphere", 55.0)] == 900.0


def test_scene_run_json_reports_residual_and_memory(capsys, tmp_path):
    import json
    from nsim_theory.cli import main
    assert main(["scene", "run", "pinned-sphere", "--preset", "quick", "--param", "probes=0", "--json",
                 "--cache", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["success"] and 0 < out["relative_residual"] <= 1e-8
    assert out["peak_memory_mb"] > 0 and out["wall_s"] > 0 and out["cpu_s"] > 0 and out["keep_freed_memory"] is True


@pytest.mark.parametrize("env, expect, kept", [("1", "heap, freed memory kept", "True"),
                                               ("0", "default (NSIM_KEEP_FREED_MEMORY=0)", "False")])
def test_bench_keeps_freed_memory_unless_told_not_to(env, expect, kept):
    import os
    import subprocess
    import sys
    code = ("from lattice.bench.suites import malloc_policy; from lattice._lib.memory import freed_memory_kept; "
            "print(malloc_policy()); print(freed_memory_kept())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "NSIM_KEEP_FREED_MEMORY": env}).stdout.splitlines()
    assert out == [expect, kept]
