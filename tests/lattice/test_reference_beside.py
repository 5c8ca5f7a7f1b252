"""The reference curve computed on a process pool beside the scene (``workers`` > 1): the same
numbers as computed before it, cached even when the scene fails, and stopped on Ctrl-C."""
import multiprocessing
import os

import pytest
from threadpoolctl import threadpool_info

from lattice.scenes import run_scene, runners

QUICK = dict(radius=6.0, probes=20, linear_control=False)        # the quick pinned sphere, smaller


def _references(cache):
    return sorted(p.name for p in cache.glob("reference-*.npz"))


def test_a_reference_beside_the_scene_gives_the_numbers_of_one_computed_first(tmp_path):
    serial = run_scene("pinned-sphere", "quick", params=QUICK, cache_dir=tmp_path / "one")
    beside = run_scene("pinned-sphere", "quick", params=QUICK, cache_dir=tmp_path / "two", workers=2)
    assert beside.timings["reference_beside"] and beside.timings["reference_wait_s"] >= 0
    assert "reference_beside" not in serial.timings
    a, b = serial.to_dict(), beside.to_dict()
    for key in ("success", "calibration_a", "k0", "within_factor_2", "decay_exponent", "regression_exponent",
                "outside_nsim"):
        assert a[key] == b[key], key             # the fixed count: identical realisations either way
    assert _references(tmp_path / "one") == _references(tmp_path / "two")
    again = run_scene("pinned-sphere", "quick", params=QUICK, cache_dir=tmp_path / "two", workers=2)
    assert again.timings["reference_cached"] and "reference_beside" not in again.timings


def _threads() -> dict:
    """BLAS threads per library (MKL's own limit is what PARDISO obeys; its OpenMP runtime may load later)."""
    return {i["filepath"]: i["num_threads"] for i in threadpool_info() if i["internal_api"] in ("mkl", "openblas")}


def test_a_scene_that_fails_beside_the_reference_still_caches_it(tmp_path, monkeypatch):
    seen = {}

    def boom(*args, **kwargs):
        seen.update(_threads())
        raise RuntimeError("the scene broke")

    before = _threads()
    monkeypatch.setattr(runners, "pinned_sphere", boom)
    with pytest.raises(RuntimeError, match="the scene broke"):
        run_scene("pinned-sphere", "quick", params=QUICK, cache_dir=tmp_path, workers=2)
    # beside 2 workers the scene's BLAS/MKL pools got the cores they leave (>= 1); restored after
    assert seen and set(seen.values()) == {max(1, (os.cpu_count() or 1) - 2)}
    after = _threads()
    assert {k: after[k] for k in before} == before
    assert len(_references(tmp_path)) == 1       # waited for, and cached: a rerun starts from it
    assert not multiprocessing.active_children()
    monkeypatch.undo()
    rerun = run_scene("pinned-sphere", "quick", params=QUICK, cache_dir=tmp_path, workers=2)
    assert rerun.success and rerun.timings["reference_cached"]


def test_ctrl_c_in_the_scene_stops_the_reference_workers(tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runners, "pinned_sphere", interrupted)
    # a reference that takes a while (R = 10 realisations), so that it is still running at the interrupt
    with pytest.raises(KeyboardInterrupt):
        run_scene("pinned-sphere", "quick", params=dict(QUICK, reference_radius=10.0, realisations=4),
                  cache_dir=tmp_path, workers=2)
    assert _references(tmp_path) == []           # not finished, not cached, not waited for
    assert not multiprocessing.active_children()

