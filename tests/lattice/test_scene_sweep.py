"""``nsim scene sweep NAME`` for the NSIM scenes: the same runs as ``nsim scene run NAME`` (checked
against direct :func:`lattice.scenes.run_scene` calls), one record per task, one cache computed
once, reruns that reuse finished tasks (and rerun one whose record is gone), ``--set`` over a
preset key, refusals in one line before any work."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from lattice.scenes import read_records, run_scene
from nsim_theory.cli import main

SWEEP = ["scene", "sweep", "pinned-sphere", "--preset", "quick"]


def _cli(args: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(args)
    return rc, out.getvalue(), err.getvalue()


def _flat(d: dict, prefix: str = "") -> dict[str, float]:
    """The finite numbers of a run's summary by dotted key, timings and the seed echo aside (the
    test's own flattening, not the sweep's)."""
    out = {}
    for k, v in d.items():
        key = prefix + k
        if k in ("params", "seed") and not prefix or "timings" in k or k.endswith("wall_s"):
            continue
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out[key] = float(v)
    return out


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """``nsim scene sweep pinned-sphere --preset quick --seeds 0 1 --jobs 2`` from an empty
    cache (the default DIR/cache, which the other tests share)."""
    out = tmp_path_factory.mktemp("nsim-sweep") / "sweep"
    rc, stdout, stderr = _cli([*SWEEP, "--seeds", "0", "1", "--jobs", "2", "--out", str(out), "--json"])
    assert rc == 0, stderr
    return out, json.loads(stdout)


def test_a_sweep_runs_what_scene_run_runs_and_writes_its_records(swept):
    out, report = swept
    assert report["counts"] == {"computed": 2, "reused": 0, "failed": 0} and report["preset"] == "quick"
    records = read_records(out / "records", "pinned-sphere", "quick")
    assert [r.seed for r in records] == [0, 1]
    (agg,) = report["aggregate"]
    assert agg["seeds"] == [0, 1]
    for i, rec in enumerate(records):
        direct = run_scene("pinned-sphere", "quick", seed=rec.seed, cache_dir=out / "cache").to_dict()
        want = _flat(direct)
        assert len(want) > 100 and "metrics.within_factor_2.value" in want
        got = {k: st["values"][i] for k, st in agg["scalars"].items() if not k.endswith("wall_s")
               and "timings" not in k and st["values"][i] is not None}       # None: not in this seed's run
        assert set(got) == set(want)
        for k, v in want.items():
            assert got[k] == pytest.approx(v, rel=1e-9, abs=1e-12), k
        stored = _flat(rec.summary)
        assert {k: stored[k] for k in want} == pytest.approx(want, rel=1e-9, abs=1e-12)
        assert rec.summary["command"].startswith("nsim scene sweep pinned-sphere --preset quick")
        assert len(rec.arrays["probe_k_lin"]) == direct["probes"] and np.isfinite(rec.arrays["probe_k_lin"]).any()
    st = agg["scalars"]["metrics.within_factor_2.value"]
    assert st["mean"] == pytest.approx(np.mean(st["values"])) and st["std"] == pytest.approx(np.std(st["values"], ddof=1))


def test_the_tasks_share_one_cache_filled_once(swept):
    out, report = swept
    cache = out / "cache"
    assert report["cache"] == str(cache)
    assert len(list(cache.glob("reference-*.npz"))) == 1 and len(list(cache.glob("macro-isotropic-*.npz"))) == 1
    timings = {t["seed"]: json.loads(Path(t["file"]).read_text())["result"]["timings"] for t in report["tasks"]}
    assert not timings[0]["reference_cached"] and not timings[0]["macro_cached"]
    assert timings[1]["reference_cached"] and timings[1]["macro_cached"]


def test_a_rerun_reuses_every_finished_task(swept):
    out, report = swept
    rc, stdout, stderr = _cli([*SWEEP, "--seeds", "0", "1", "--jobs", "2", "--out", str(out), "--json"])
    assert rc == 0, stderr
    again = json.loads(stdout)
    assert again["counts"] == {"computed": 0, "reused": 2, "failed": 0}
    assert again["aggregate"] == report["aggregate"]


def test_a_task_whose_record_is_gone_runs_again(swept, tmp_path):
    out, _ = swept
    args = ["scene", "sweep", "reference-curve", "--preset", "quick", "--seeds", "0", "1", "--cache",
            str(out / "cache"), "--out", str(tmp_path), "--json"]
    assert _cli(args)[0] == 0
    (tmp_path / "records" / "reference-curve" / "quick" / "seed-1.json").unlink()
    rc, stdout, stderr = _cli(args)
    assert rc == 0 and "record" in stderr and "missing" in stderr
    assert [t["status"] for t in json.loads(stdout)["tasks"]] == ["reused", "computed"]
    assert [r.seed for r in read_records(tmp_path / "records", "reference-curve", "quick")] == [0, 1]


def test_set_varies_a_preset_key_with_a_record_folder_per_value(swept, tmp_path):
    out, _ = swept
    rc, stdout, stderr = _cli([*SWEEP, "--seeds", "0", "--set", "probes=20,30", "--cache", str(out / "cache"),
                               "--out", str(tmp_path), "--json"])
    assert rc == 0, stderr
    report = json.loads(stdout)
    assert [g["params"]["probes"] for g in report["aggregate"]] == [20, 30]
    for g in report["aggregate"]:
        n = g["params"]["probes"]
        assert g["scalars"]["probes"]["values"] == [n]
        (rec,) = read_records(tmp_path / "records" / f"probes-{n}", "pinned-sphere", "quick")
        assert rec.summary["params"]["probes"] == n and len(rec.arrays["probe_k_lin"]) == n
    assert not (tmp_path / "records" / "pinned-sphere").exists()     # not the preset as it is


@pytest.mark.parametrize("extra, message", [
    (["--figures"], "unrecognized arguments: --figures"),
    (["--bogus", "1"], "unrecognized arguments: --bogus"),
    (["--preset", "huge"], "invalid choice"),
    (["--set", "semi_axes=1,2"], "not an option"),
    (["--set", "probes=20,x"], "probes expects int"),
    (["--probes", "20", "--param", "probes=30"], "given both"),
    (["--radius", "4"], "does not fit"),
    (["--seeds", "-1"], "seed"),
    (["--workers", "0"], "--workers must be"),
    (["--cache", "c", "--no-cache"], "exclude each other"),
    (["--param", "seed=2"], "not a preset key"),
])
def test_refusals_are_one_line_before_any_work(tmp_path, extra, message):
    args = [*SWEEP, "--seeds", "0", "--out", str(tmp_path / "out"), *extra]
    if "--seeds" in extra:
        args = [*SWEEP, "--out", str(tmp_path / "out"), *extra]
    rc, _, err = _cli(args)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and message in lines[0], err
    assert not (tmp_path / "out").exists()
