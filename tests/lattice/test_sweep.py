"""Sweeps of MODULE:FUNCTION scenes (the bare builders among them): tasks and names, failures that
do not stop the others, a killed worker, a killed sweep resumed to the same files, pinned BLAS
threads, context keywords, the first task of each set alone, the Dask path on a LocalCluster.
The NSIM scenes' sweeps: tests/lattice/test_scene_sweep.py."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from lattice.run.sweep import SweepError, Task, aggregate, expand_tasks, run_sweep, scalars, scene_parameters
from nsim_theory import __version__

#: the bare pinned-sphere builder (the name ``pinned-sphere`` is the NSIM scene)
BUILDER = "lattice.scenes.builders:pinned_sphere"
#: a tiny pinned sphere (767 nodes, well under a second a task)
TINY = {"radius": 5.0, "contraction": 0.3, "cell_radius": 1.6, "fiber_length": 4, "probes": 3, "margin": 1.0}
TINY_CLI = ["--radius", "5", "--contraction", "0.3", "--cell-radius", "1.6", "--fiber-length", "4",
            "--probes", "3", "--margin", "1"]
HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


# --------------------------------------------------------------- test scenes (importable by workers)
class _Result:
    def __init__(self, **values):
        self.values = values

    def to_dict(self):
        return dict(self.values)


def flaky(seed: int, scale: float = 1.0, fail_on: int = 1):
    """Raises for one seed; otherwise a deterministic scalar."""
    if seed == fail_on:
        raise ValueError(f"seed {seed} is refused")
    return _Result(value=scale * (seed + 1), success=True, nested={"half": scale * (seed + 1) / 2})


def killer(seed: int, kill: int = 2):
    """Kills its own worker process for one seed."""
    if seed == kill:
        os.kill(os.getpid(), signal.SIGKILL)
    return _Result(value=float(seed))


def blas_threads(seed: int):
    """How many threads the BLAS libraries of this worker use, and the environment's setting."""
    import numpy  # noqa: F401  (loads the BLAS)
    from threadpoolctl import threadpool_info
    info = [i for i in threadpool_info() if i.get("user_api") == "blas"]
    return _Result(blas=max((i["num_threads"] for i in info), default=-1),
                   env=int(os.environ.get("OPENBLAS_NUM_THREADS", "-1")))


def stamped(seed: int, folder: str = "", key: int = 0, nap: float = 0.4):
    """Sleeps ``nap`` s and writes when it started and ended to ``folder/<key>-<seed>.txt``."""
    t0 = time.time()
    time.sleep(nap)
    Path(folder, f"{key}-{seed}.txt").write_text(f"{t0!r} {time.time()!r}")
    return {"value": float(seed)}


def nested_pool(seed: int):
    """Runs part of its work on a process pool of its own, as an NSIM task's reference does."""
    import concurrent.futures as cf
    import multiprocessing
    with cf.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return {"value": float(pool.submit(abs, -seed - 1).result())}


def _scene(fn) -> str:
    return f"{__name__}:{fn.__name__}"


def _strip(obj):
    """A result file without its timings (the only part that may differ between runs)."""
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if not (k.endswith("_s") or "timings" in k)}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _files(folder: Path) -> dict[str, dict]:
    return {p.name: _strip(json.loads(p.read_text())) for p in sorted(folder.glob("*.json"))}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted sweep of the tiny pinned sphere, seeds 0-3, in this process (a thread)."""
    out = tmp_path_factory.mktemp("reference")
    res = run_sweep(BUILDER, seeds=range(4), params=TINY, out=out, executor=ThreadPoolExecutor(1))
    assert res.counts == {"computed": 4, "reused": 0, "failed": 0}
    return out, res


# --------------------------------------------------------------- tasks, names, parameters
def test_tasks_grid_and_names():
    tasks = expand_tasks(BUILDER, [0, 1], {"radius": 5.0}, {"mu": [20.0, 50.0], "probes": [1, 2]})
    assert len(tasks) == 8
    names = [t.filename() for t in tasks]
    assert len(set(names)) == 8
    t = tasks[0]
    assert t.params == {"radius": 5.0, "mu": 20.0, "probes": 1}
    assert names[0].startswith("lattice.scenes.builders_pinned_sphere_seed-0_") and f"nsim-{__version__}" in names[0]
    assert "mu-20.0" in names[0] and "radius-5.0" in names[0] and names[0].endswith(".json")
    # another version or another fixed parameter is another file
    assert t.filename("9.9.9") != names[0]
    # an int for a float option is the same task as the float
    assert expand_tasks(BUILDER, [0], {"radius": 5})[0].filename() == \
        expand_tasks(BUILDER, [0], {"radius": 5.0})[0].filename()
    assert Task(BUILDER, 0, {"radius": 6.0, "mu": 20.0, "probes": 1}).filename() != names[0]
    # characters that cannot go in a name are replaced, and the hash keeps names apart
    a, b = Task("s", 0, {"law": "a/b"}).filename(), Task("s", 0, {"law": "a_b"}).filename()
    assert "/" not in a and a != b
    with pytest.raises(SweepError, match="repeat"):
        expand_tasks(BUILDER, [0, 0])
    with pytest.raises(SweepError, match="both fixed and varied"):
        expand_tasks(BUILDER, [0], {"mu": 1.0}, {"mu": [2.0]})
    with pytest.raises(SweepError, match="unknown scene"):
        run_sweep("no-such-scene", seeds=[0], out="unused")


def test_scene_parameters_from_signatures():
    ps = scene_parameters(BUILDER)
    assert ps["radius"].kind is float and ps["fiber_length"].kind is int and ps["steps"].kind is int
    assert "seed" not in ps and "callback" not in ps and "network" not in ps
    ec = scene_parameters("lattice.scenes.builders:ellipsoid_cell")
    assert ec["semi_axes"].length == 3 and ec["baseline"].kind is bool
    assert ps["radius"].parse("6") == 6.0
    with pytest.raises(SweepError):
        ps["probes"].parse("2.5")


def test_scalars_and_aggregate_by_an_independent_route(tmp_path):
    import numpy as np
    from scipy import stats
    assert scalars({"a": 1, "b": {"c": 2.5, "d": True, "seed": 4}, "params": {"x": 1}, "seed": 3, "e": [1, 2],
                    "f": None}) == {"a": 1.0, "b.c": 2.5, "b.seed": 4.0}
    reports = run_sweep(_scene(flaky), seeds=[0, 2, 3, 4], grid={"scale": [1.0, 3.0]}, out=tmp_path,
                        executor=ThreadPoolExecutor(2)).tasks
    groups = aggregate(reports)
    assert len(groups) == 2
    for g in groups:
        x = g["params"]["scale"] * (np.array([0, 2, 3, 4]) + 1.0)
        st = g["scalars"]["value"]
        assert st["n"] == 4 and st["mean"] == pytest.approx(x.mean())
        lo, hi = stats.t.interval(0.95, 3, loc=x.mean(), scale=stats.sem(x))
        assert st["ci95"] == pytest.approx([lo, hi], rel=1e-12)
        assert st["std"] == pytest.approx(x.std(ddof=1)) and st["values"] == list(x) and g["seeds"] == [0, 2, 3, 4]
        assert g["scalars"]["nested.half"]["mean"] == pytest.approx(x.mean() / 2)


# --------------------------------------------------------------- failures
def test_a_failed_task_does_not_stop_the_others(tmp_path):
    calls = []
    res = run_sweep(_scene(flaky), seeds=[0, 1, 2, 3], out=tmp_path, executor=ThreadPoolExecutor(2),
                    callback=lambda r, done, total: calls.append((r.seed, r.status, done, total)))
    status = {t.seed: t.status for t in res.tasks}
    assert status == {0: "computed", 1: "failed", 2: "computed", 3: "computed"}
    failed = res.tasks[1]
    assert failed.file is None and "ValueError: seed 1 is refused" in failed.message
    assert sorted(c[0] for c in calls) == [0, 1, 2, 3] and sorted(c[2] for c in calls) == [1, 2, 3, 4]
    assert not res.success and res.aggregate[0]["failed"] == 1 and res.aggregate[0]["n"] == 3
    assert len(list(tmp_path.glob("*.json"))) == 3
    # a rerun reuses the three and tries the failed one again
    again = run_sweep(_scene(flaky), seeds=[0, 1, 2, 3], out=tmp_path, executor=ThreadPoolExecutor(2))
    assert [t.status for t in again.tasks] == ["reused", "failed", "reused", "reused"]
    summary = again.summary()
    assert {"tasks", "aggregate", "counts"} <= set(summary)
    assert set(summary["tasks"][0]) >= {"seed", "params", "status", "file", "wall_s"}
    json.dumps(summary, allow_nan=False)


def test_only_a_file_of_the_same_task_and_version_is_reused(tmp_path):
    scene = _scene(flaky)
    first = run_sweep(scene, seeds=[0, 2], out=tmp_path, executor=ThreadPoolExecutor(1))
    a, b = (Path(t.file) for t in first.tasks)
    doc = json.loads(a.read_text())
    doc["task"]["params"] = {"scale": 2.0}          # a file under this name that holds another task
    a.write_text(json.dumps(doc))
    stale = tmp_path / f".{a.name}.x1y2.tmp"         # what a write cut off by a kill leaves
    stale.write_text("{")
    again = run_sweep(scene, seeds=[0, 2], out=tmp_path, executor=ThreadPoolExecutor(1))
    assert [t.status for t in again.tasks] == ["computed", "reused"]
    assert json.loads(a.read_text())["task"]["params"] == {} and not stale.exists()
    other = run_sweep(scene, seeds=[0, 2], out=tmp_path, executor=ThreadPoolExecutor(1), version="0.0.0")
    assert [t.status for t in other.tasks] == ["computed", "computed"]
    assert len(list(tmp_path.glob("*.json"))) == 4 and b.exists()


def test_a_killed_worker_fails_its_task_only(tmp_path):
    res = run_sweep(_scene(killer), seeds=[0, 1, 2], grid={"kill": [1]}, out=tmp_path, workers=2)
    status = {t.seed: t.status for t in res.tasks}
    assert status == {0: "computed", 1: "failed", 2: "computed"}
    assert "worker process died" in res.tasks[1].message
    assert sorted(re.search(r"_seed-(\d+)_", p.name).group(1) for p in tmp_path.glob("*.json")) == ["0", "2"]
    assert not list(tmp_path.glob(".*.running"))


def test_blas_threads_pinned_in_each_worker(tmp_path, monkeypatch):
    # the workers inherit 2 from the environment; the sweep must bring them to what it says
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        monkeypatch.setenv(var, "2")
    res = run_sweep(_scene(blas_threads), seeds=[0], out=tmp_path, workers=1, threads_per_worker=1)
    assert res.threads_per_worker == 1
    for t in res.tasks:
        assert t.status == "computed"
        if t.result["blas"] == -1:
            pytest.skip("threadpoolctl finds no BLAS library here")
        assert t.result["blas"] == 1 and t.result["env"] == 1


# --------------------------------------------------------------- context, the first task of each set alone
def test_context_reaches_every_task_and_names_no_file(tmp_path):
    marks = tmp_path / "marks"
    marks.mkdir()
    res = run_sweep(_scene(stamped), seeds=[0, 1], params={"nap": 0.0}, out=tmp_path / "out",
                    executor=ThreadPoolExecutor(1), context={"folder": str(marks)})
    assert res.counts["computed"] == 2 and sorted(p.name for p in marks.iterdir()) == ["0-0.txt", "0-1.txt"]
    assert [t.params for t in res.tasks] == [{"nap": 0.0}, {"nap": 0.0}]
    assert [Path(t.file).name for t in res.tasks] == [t.filename() for t in expand_tasks(_scene(stamped), [0, 1],
                                                                                          {"nap": 0.0})]
    with pytest.raises(SweepError, match="both a task parameter and context"):
        run_sweep(_scene(stamped), seeds=[0], params={"folder": "x"}, out=tmp_path / "no", context={"folder": "y"})


def test_first_task_of_each_set_runs_alone_before_the_others(tmp_path):
    """Two workers, two sets of three seeds: seed 0 of each set ends before its other seeds start
    (the NSIM sweep relies on it so that one task fills the shared cache)."""
    res = run_sweep(_scene(stamped), seeds=[0, 1, 2], grid={"key": [0, 1]}, out=tmp_path / "out", workers=2,
                    context={"folder": str(tmp_path)}, first_alone=True)
    assert res.counts["computed"] == 6
    times = {p.stem: [float(v) for v in p.read_text().split()] for p in tmp_path.glob("*.txt")}
    for key in (0, 1):
        first_end = times[f"{key}-0"][1]
        assert all(first_end <= times[f"{key}-{s}"][0] for s in (1, 2)), times


# --------------------------------------------------------------- resume after a kill
def _cli(*args, **kw):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(HERE)]), OPENBLAS_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "nsim_theory", "scene", "sweep", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_killed_sweep_resumes_to_identical_files(tmp_path, reference):
    ref_dir, _ = reference
    out = tmp_path / "sweep"
    args = [BUILDER, *TINY_CLI, "--seeds", "0", "1", "2", "3", "--jobs", "1", "--out", str(out)]
    proc = _cli(*args, start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(out.glob("*.json"))) < 2 and proc.poll() is None:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)        # the sweep and its worker, at once
    _, stderr = proc.communicate()
    done = {p.name: p.read_bytes() for p in out.glob("*.json")}
    assert 2 <= len(done) < 4, f"the kill did not land part-way ({len(done)} of 4 files): {stderr[-2000:]}"
    # a partial file of one missing task (as a non-atomic writer would leave it) is recomputed
    missing = sorted(set(p.name for p in ref_dir.glob("*.json")) - set(done))
    (out / missing[0]).write_text('{"task": {"scene": "pinned-sphere", "se')
    proc = _cli(*args, "--json")
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    report = json.loads(stdout)
    status = {Path(t["file"]).name: t["status"] for t in report["tasks"]}
    assert {n for n, s in status.items() if s == "reused"} == set(done)
    assert {n for n, s in status.items() if s == "computed"} == set(missing)
    assert report["counts"] == {"computed": len(missing), "reused": len(done), "failed": 0}
    assert {p.name: p.read_bytes() for p in out.glob("*.json") if p.name in done} == done   # not rewritten
    assert _files(out) == _files(ref_dir)       # the same files as the uninterrupted sweep, timings aside
    agg = report["aggregate"][0]
    assert agg["n"] == 4 and agg["scalars"]["k_lin.median"]["ci95"] is not None


# --------------------------------------------------------------- Dask
def test_dask_local_cluster_gives_the_same_files(tmp_path, reference):
    pytest.importorskip("distributed")
    ref_dir, _ = reference
    res = run_sweep(BUILDER, seeds=[0, 1], params=TINY, out=tmp_path, scheduler="dask", workers=1)
    assert res.scheduler == "dask" and res.counts == {"computed": 2, "reused": 0, "failed": 0}
    got = _files(tmp_path)
    ref = _files(ref_dir)
    assert got == {k: ref[k] for k in got}


def test_dask_local_workers_may_start_processes_of_their_own(tmp_path):
    pytest.importorskip("distributed")
    res = run_sweep(_scene(nested_pool), seeds=[2], out=tmp_path, scheduler="dask", workers=1)
    assert res.counts == {"computed": 1, "reused": 0, "failed": 0}, res.tasks[0].message
    assert res.tasks[0].result["value"] == 3.0


# --------------------------------------------------------------- CLI refusals
@pytest.mark.parametrize("extra, message", [
    (["--set", "nosuch=1,2"], "not an option"),
    (["--set", "radius=5,6"], "both"),
    (["--set", "mu"], "KEY=V1,V2"),
    (["--scheduler", "tcp://127.0.0.1:1", "--jobs", "2"], "brings its own workers"),
    (["--jobs", "0"], "--jobs must be"),
    (["--bogus"], "unrecognized arguments: --bogus"),
])
@pytest.mark.parametrize("scene", [BUILDER, "pinned-sphere"])
def test_cli_refuses_bad_input_in_one_line(tmp_path, scene, extra, message):
    import contextlib
    import io

    from nsim_theory.cli import main
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["scene", "sweep", scene, "--radius", "5", "--seeds", "0", "--out", str(tmp_path), *extra])
    assert rc == 2
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
    assert not list(tmp_path.glob("*.json"))


@pytest.mark.parametrize("flag, malloc", [([], "heap, freed memory kept"), (["--no-keep-freed-memory"], "default")])
def test_cli_sweeps_a_module_function_and_sets_the_malloc_policy_in_each_worker(tmp_path, flag, malloc):
    """MODULE:FUNCTION scenes (here the decay study's record) through the CLI; freed memory is
    kept in each worker by default (lattice._lib.memory.keep_freed_memory), not with the flag."""
    from nsim_theory.cli import main
    rc = main(["scene", "sweep", "lattice.bench.decay:decay_record", "--radius", "8", "--cell-radius", "2",
               "--contraction", "0.3", "--fiber-length", "5", "--margin", "1.5", "--n-boot", "10", "--law", "linear",
               "--seeds", "3", "--jobs", "1", "--out", str(tmp_path), *flag])
    assert rc == 0
    (path,) = tmp_path.glob("*.json")
    doc = json.loads(path.read_text())
    assert doc["result"]["malloc"] == malloc and doc["result"]["seed"] == 3 and doc["result"]["success"]
