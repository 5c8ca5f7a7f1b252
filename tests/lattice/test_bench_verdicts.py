"""nsim bench verdicts: each scene's seeds as a sweep, the records gathered, the verdicts judged."""

import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest

from lattice.bench import verdicts as bench

RECORDS = Path(__file__).resolve().parents[2] / "docs" / "records"


def test_the_bench_runs_each_scene_as_a_sweep_and_judges_the_gathered_records(monkeypatch):
    """A stand-in for run_scene_sweep copies the stored default records (nothing is solved): the
    bench must ask for every scene the claims need, the reference curve once on both processes,
    and judge what the sweeps wrote as the stored records are judged (9 holds, 6 deviates)."""
    asked = []

    def sweep(scene, preset, *, seeds, out, cache_dir, workers, jobs, command):
        asked.append((scene, preset, tuple(seeds), workers, jobs))
        shutil.copytree(RECORDS / scene / preset, Path(out) / "records" / scene / preset)
        return SimpleNamespace(tasks=[SimpleNamespace(status="computed", seed=s, message=None) for s in seeds])
    monkeypatch.setattr(bench, "run_scene_sweep", sweep)
    res = bench.run_verdicts(jobs=2)
    assert [a[0] for a in asked] == ["reference-curve", "ellipsoid-cell", "homogeneous-prestrain", "pinned-sphere",
                                     "macro-calibration"]
    assert asked[0] == ("reference-curve", "default", (0,), 2, 1)
    assert all(a[2] == (0, 1, 2, 3, 4) and a[3:] == (1, 2) for a in asked[1:])
    assert res["verdicts"] == {"holds": 9, "deviates": 6, "undecided": 3}
    assert set(res["per_scene_s"]) == {a[0] for a in asked} and res["jobs"] == 2


def test_a_failed_task_stops_the_bench_with_its_reason(monkeypatch):
    def sweep(scene, preset, *, seeds, out, cache_dir, workers, jobs, command):
        return SimpleNamespace(tasks=[SimpleNamespace(status="failed", seed=0, message="MemoryError: box")])
    monkeypatch.setattr(bench, "run_scene_sweep", sweep)
    with pytest.raises(RuntimeError, match="reference-curve seed 0 failed: MemoryError: box"):
        bench.run_verdicts(quick=True)
