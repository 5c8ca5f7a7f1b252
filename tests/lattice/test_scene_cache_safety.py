"""The disk caches of lattice are data, checked before use: a damaged, foreign, wrong-shaped or
hostile entry -- a reference curve's npz, a macro box's npz or JSON, a sweep's task file -- is
recomputed and replaced after one warning naming its file; nothing in it runs, nothing raises."""

from __future__ import annotations

import json
import logging
import os
import pickle
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from lattice._lib import store
from lattice._lib.store import HEADER, write_json_entry, write_npz_entry
from lattice.run import sweep
from lattice.run.sweep import run_sweep
from lattice.scenes import ReferenceBeside, cached_macro, cached_reference, run_scene
from nsim_theory import as_law
from nsim_theory.cli import main

LAW = as_law("exp(50*x) - 1")
SEEDS = (1000, 1001)
ROOT = Path(__file__).resolve().parents[2]
MARKER = "nsim-cache-payload-ran"


class Payload:
    """Unpickling this touches a marker file: the test fails if any loader runs it."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def reference(cache, timings=None):
    timings = {} if timings is None else timings
    return cached_reference(LAW, 4.0, 5, SEEDS, cache, timings), timings


def macro(cache):
    timings = {}
    return cached_macro(LAW, 2, 5, 4, "isotropic", 0, cache, timings), timings


def same_reference(a, b) -> None:
    A, B = a.arrays(), b.arrays()
    assert A.keys() == B.keys()
    for k in A:
        if k != "cpu_each":         # CPU seconds differ from run to run
            np.testing.assert_array_equal(A[k], B[k], err_msg=k)
    assert (a.k0, a.k0_err, a.k0_spread, a.seeds) == (b.k0, b.k0_err, b.k0_spread, b.seeds)


def same_macro(a, b) -> None:
    for k, v in a.arrays().items():
        np.testing.assert_array_equal(v, b.arrays()[k], err_msg=k)
    strip = lambda d: {k: v for k, v in d.items() if k != "wall_s"}       # noqa: E731
    assert strip(a.to_dict()) == strip(b.to_dict())


def warnings_of(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    """A reference curve and a macro box computed into an empty cache."""
    folder = tmp_path_factory.mktemp("fresh-cache")
    ref, t_ref = reference(folder)
    mac, t_mac = macro(folder)
    assert not t_ref["reference_cached"] and not t_mac["macro_cached"]
    return {"folder": folder, "reference": ref, "macro": mac}


@pytest.fixture
def cache(tmp_path, fresh):
    """A copy of the fresh cache, for a test to damage."""
    for p in fresh["folder"].iterdir():
        shutil.copy(p, tmp_path / p.name)
    return tmp_path


def entry(cache: Path, pattern: str) -> Path:
    (path,) = cache.glob(pattern)
    return path


def recomputed_once(cache: Path, pattern: str, damage, load, cached_key: str, same, caplog) -> None:
    """Damage the entry matching ``pattern``: the next read warns once naming it, recomputes the
    right value and runs no payload; the read after that takes the replaced entry silently."""
    path = entry(cache, pattern)
    damage(path)
    caplog.set_level(logging.WARNING, logger="lattice.progress")
    got, timings = load(cache)
    (warning,) = warnings_of(caplog)
    assert str(path) in warning and "unusable" in warning
    assert not timings[cached_key]
    same(got)
    assert not (cache / MARKER).exists()
    caplog.clear()
    again, timings = load(cache)
    assert timings[cached_key] and warnings_of(caplog) == []
    same(again)


# ----------------------------------------------------------------------------- npz damage
def members(path: Path) -> tuple[dict, dict]:
    """The arrays of an npz entry and its header."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return arrays, json.loads(str(arrays.pop(HEADER)[()]))


def resave(path: Path, arrays: dict, header: dict | None) -> None:
    """The npz rewritten as given (the header kept as is: its checksum may no longer fit)."""
    extra = {} if header is None else {HEADER: np.array(json.dumps(header))}
    with open(path, "wb") as fh:
        np.savez(fh, **arrays, **extra)


def rewrite(path: Path, change) -> None:
    """The npz rewritten with ``change(arrays)`` applied and a fresh, valid checksum: a wrong shape
    that no checksum can catch."""
    arrays, header = members(path)
    change(arrays)
    write_npz_entry(path, header["kind"], header["schema"], header["key"], arrays)


def edit_header(**fields):
    def damage(path: Path) -> None:
        arrays, header = members(path)
        for k, v in fields.items():
            if k in header:
                header[k] = v
            else:
                header["key"][k] = v
        resave(path, arrays, header)
    return damage


def truncated(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:100])


def emptied(path: Path) -> None:
    path.write_bytes(b"")


def garbage(path: Path) -> None:
    path.write_bytes(b"this is not an archive\n" * 10)


def a_pickle(path: Path) -> None:
    path.write_bytes(pickle.dumps(Payload(path.parent / MARKER)))


def an_npy(path: Path) -> None:
    with open(path, "wb") as fh:
        np.save(fh, np.arange(5.0))


def old_format(path: Path) -> None:
    """What code before the entry header wrote: the same arrays, no header."""
    arrays, _ = members(path)
    resave(path, arrays, None)


def corrupted(name: str):
    """One number of ``name`` changed, the archive still valid and the header kept."""
    def damage(path: Path) -> None:
        arrays, header = members(path)
        a = arrays[name].copy()
        a.flat[0] = a.flat[0] * 2 + 1
        arrays[name] = a
        resave(path, arrays, header)
    return damage


def object_array(name: str):
    """``name`` replaced by an object array whose unpickling would run code."""
    def damage(path: Path) -> None:
        arrays, header = members(path)
        arrays[name] = np.array([Payload(path.parent / MARKER), 1.0], dtype=object)
        resave(path, arrays, header)
    return damage


NPZ_DAMAGE = {
    "truncated": truncated, "empty": emptied, "not-an-archive": garbage, "a-pickle": a_pickle, "an-npy": an_npy,
    "old-format": old_format, "other-kind": edit_header(kind="macro-arrays"), "other-schema": edit_header(schema=2),
    "other-epoch": edit_header(cache_epoch=5), "other-version": edit_header(library_version="0.0.1"),
    "header-not-json": lambda p: header_as(p, np.array("{not json")),
    "header-an-object-array": lambda p: header_as(p, np.array([Payload(p.parent / MARKER)], dtype=object)),
}


def header_as(path: Path, header: np.ndarray) -> None:
    arrays, _ = members(path)
    resave(path, {**arrays, HEADER: header}, None)


def _drop_last_force(a: dict) -> None:
    nf = len(a["forces"])
    for k, v in list(a.items()):
        if v.ndim and v.shape[-1] == nf and k != "seeds":
            a[k] = v[..., :-1]


REFERENCE_DAMAGE = {
    **NPZ_DAMAGE,
    "corrupted-k_nl": corrupted("k_nl"), "corrupted-seeds": corrupted("seeds"),
    "object-array": object_array("k_nl"),
    "fewer-forces": lambda p: rewrite(p, _drop_last_force),
    "other-forces": lambda p: rewrite(p, lambda a: a.update(forces=a["forces"] * 2)),
    "no-k_nl": lambda p: rewrite(p, lambda a: a.pop("k_nl")),
    "k_nl_each-transposed": lambda p: rewrite(p, lambda a: a.update(k_nl_each=a["k_nl_each"].T.copy())),
    "n_curves-as-text": lambda p: rewrite(p, lambda a: a.update(n_curves=a["n_curves"].astype(str))),
    "other-seeds": lambda p: rewrite(p, lambda a: a.update(seeds=a["seeds"] + 1)),
    "one-realisation-less": lambda p: rewrite(p, lambda a: a.update(
        {k: a[k][:1] for k in ("seeds", "k_nl_each", "displacements_each", "k0_each", "forces_run", "cpu_each")})),
    "an-extra-array": lambda p: rewrite(p, lambda a: a.update(extra=np.zeros(3))),
    "unknown-stop-reason": lambda p: rewrite(p, lambda a: a.update(
        stop_reason=np.array(["because"] * len(a["forces"])))),
}

MACRO_NPZ_DAMAGE = {
    **{k: v for k, v in NPZ_DAMAGE.items() if k != "other-kind"},
    "other-kind": edit_header(kind="reference"),
    "corrupted-stress": corrupted("stress"), "object-array": object_array("stress"),
    "other-strains": lambda p: rewrite(p, lambda a: a.update(strains=a["strains"] * 1.5)),
    "one-strain-less": lambda p: rewrite(p, lambda a: a.update({k: v[:-1] for k, v in a.items()})),
    "flat-tensors": lambda p: rewrite(p, lambda a: a.update(stress_tensors=a["stress_tensors"].reshape(-1, 9))),
    "converged-as-numbers": lambda p: rewrite(p, lambda a: a.update(converged=a["converged"].astype(float))),
    "no-converged": lambda p: rewrite(p, lambda a: a.pop("converged")),
    "missing": lambda p: p.unlink(),
}


@pytest.mark.parametrize("damage", sorted(REFERENCE_DAMAGE))
def test_a_reference_entry_that_cannot_be_used_is_recomputed_with_one_warning(cache, fresh, damage, caplog):
    recomputed_once(cache, "reference-*.npz", REFERENCE_DAMAGE[damage], reference, "reference_cached",
                    lambda got: same_reference(got, fresh["reference"]), caplog)


@pytest.mark.parametrize("damage", sorted(MACRO_NPZ_DAMAGE))
def test_a_macro_box_npz_that_cannot_be_used_is_recomputed_with_one_warning(cache, fresh, damage, caplog):
    recomputed_once(cache, "macro-*.npz", MACRO_NPZ_DAMAGE[damage], macro, "macro_cached",
                    lambda got: same_macro(got, fresh["macro"]), caplog)


# ----------------------------------------------------------------------------- JSON damage
def json_doc(path: Path) -> dict:
    return json.loads(path.read_text())


def json_header(**fields):
    def damage(path: Path) -> None:
        doc = json_doc(path)
        for k, v in fields.items():
            if k in doc:
                doc[k] = v
            else:
                doc["key"][k] = v
        path.write_text(json.dumps(doc))
    return damage


def json_data(change, rehash: bool):
    """The macro summary replaced by ``change(data)``; with ``rehash`` its checksum fits again."""
    def damage(path: Path) -> None:
        doc = json_doc(path)
        data = change(doc["data"])
        if rehash:
            write_json_entry(path, doc["kind"], doc["schema"], doc["key"], data)
        else:
            path.write_text(json.dumps({**doc, "data": data}))
    return damage


MACRO_JSON_DAMAGE = {
    "truncated": truncated, "empty": emptied, "not-json": garbage,
    "not-utf8": lambda p: p.write_bytes(b"\xff\xfe{" + p.read_bytes()),
    "a-json-array": lambda p: p.write_text("[1, 2, 3]"),
    "a-json-string": lambda p: p.write_text('"macro"'),
    "nested-past-recursion": lambda p: p.write_text("[" * 200_000 + "]" * 200_000),
    "nested-100-deep": lambda p: p.write_text(json.dumps({**json_doc(p), "data": {"x": json.loads(
        "[" * 100 + "]" * 100)}})),
    "python-object-notation": lambda p: p.write_text(json.dumps(
        {"py/reduce": [{"py/function": "os.system"}, {"py/tuple": [f"touch {p.parent / MARKER}"]}]})),
    "old-format": lambda p: p.write_text(json.dumps(json_doc(p)["data"])),
    "other-kind": json_header(kind="reference"), "other-schema": json_header(schema=2),
    "schema-as-text": json_header(schema="1"),
    "other-epoch": json_header(cache_epoch=5), "other-version": json_header(library_version="0.0.1"),
    "corrupted-nodes": json_data(lambda d: {**d, "nodes": d["nodes"] + 1}, rehash=False),
    "nodes-as-text": json_data(lambda d: {**d, "nodes": "many"}, rehash=True),
    "other-geometry": json_data(lambda d: {**d, "geometry": "uniaxial"}, rehash=True),
    "no-params": json_data(lambda d: {k: v for k, v in d.items() if k != "params"}, rehash=True),
    "failures-not-text": json_data(lambda d: {**d, "failures": [1, 2]}, rehash=True),
    "data-a-list": json_data(lambda d: [d], rehash=True),
    "missing": lambda p: p.unlink(),
}


@pytest.mark.parametrize("damage", sorted(MACRO_JSON_DAMAGE))
def test_a_macro_box_json_that_cannot_be_used_is_recomputed_with_one_warning(cache, fresh, damage, caplog):
    recomputed_once(cache, "macro-*.json", MACRO_JSON_DAMAGE[damage], macro, "macro_cached",
                    lambda got: same_macro(got, fresh["macro"]), caplog)


# ----------------------------------------------------------------------------- sizes
def test_an_entry_larger_than_the_bound_is_not_read(cache, fresh, caplog, monkeypatch):
    path = entry(cache, "reference-*.npz")
    monkeypatch.setattr(store, "MAX_ENTRY_BYTES", path.stat().st_size - 1)
    caplog.set_level(logging.WARNING, logger="lattice.progress")
    ref, timings = reference(cache)
    (warning,) = warnings_of(caplog)
    assert str(path) in warning and "larger than" in warning and not timings["reference_cached"]
    same_reference(ref, fresh["reference"])


def test_arrays_that_decompress_past_the_bound_are_not_read(cache, fresh, caplog, monkeypatch):
    """A small file whose arrays inflate to more than the bound (a zip bomb) is refused unread."""
    path = entry(cache, "macro-*.npz")
    rewrite(path, lambda a: a.update(padding=np.zeros(2 ** 20)))          # 8 MiB of zeros, ~8 kB on disk
    monkeypatch.setattr(store, "MAX_ENTRY_BYTES", 2 ** 20)
    assert path.stat().st_size < 2 ** 20
    caplog.set_level(logging.WARNING, logger="lattice.progress")
    mac, timings = macro(cache)
    (warning,) = warnings_of(caplog)
    assert str(path) in warning and "more than" in warning and not timings["macro_cached"]
    same_macro(mac, fresh["macro"])


def test_a_cache_folder_that_cannot_be_written_costs_the_entry_not_the_run(tmp_path, fresh, caplog):
    blocked = tmp_path / "a-file"
    blocked.write_text("not a folder")
    caplog.set_level(logging.WARNING, logger="lattice.progress")
    ref, timings = reference(blocked)
    (warning,) = warnings_of(caplog)
    assert "not written" in warning and str(blocked) in warning and not timings["reference_cached"]
    same_reference(ref, fresh["reference"])


# ----------------------------------------------------------------------------- beside, CLI
def test_a_damaged_reference_is_recomputed_beside_the_caller(cache, fresh, caplog):
    path = entry(cache, "reference-*.npz")
    truncated(path)
    caplog.set_level(logging.WARNING, logger="lattice.progress")
    timings = {}
    with ReferenceBeside(LAW, 4.0, 5, SEEDS, cache, timings, workers=2) as beside:
        ref = beside.result()
    (warning,) = warnings_of(caplog)
    assert str(path) in warning and timings["reference_beside"] and not timings["reference_cached"]
    same_reference(ref, fresh["reference"])


SMALL = {"probes": 5, "linear_control": False}
SMALL_CLI = ["--probes", "5", "--no-linear-control"]
RESULT_KEYS = ("success", "message", "k0", "calibration_a", "decay_exponent", "within_factor_2", "outside_nsim")


def test_the_cli_recomputes_a_truncated_reference_with_one_line_on_stderr(tmp_path, capsys):
    cold = run_scene("pinned-sphere", "quick", params=SMALL, cache_dir=tmp_path).to_dict()
    path = entry(tmp_path, "reference-*.npz")
    truncated(path)
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    run = subprocess.run([sys.executable, "-m", "nsim_theory", "scene", "run", "pinned-sphere", "--preset", "quick",
                          *SMALL_CLI, "--cache", str(tmp_path), "--quiet", "--json"],
                         env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "Traceback" not in run.stderr
    (line,) = run.stderr.splitlines()
    assert str(path) in line and "unusable" in line and "not a zip file" in line
    summary = json.loads(run.stdout)
    assert not summary["timings"]["reference_cached"]
    assert {k: summary[k] for k in RESULT_KEYS} == {k: cold[k] for k in RESULT_KEYS}
    # with progress shown, the warning is one line among them
    truncated(path)
    assert main(["scene", "run", "pinned-sphere", "--preset", "quick", *SMALL_CLI, "--cache", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert [ln for ln in err.splitlines() if "unusable" in ln] == [ln for ln in err.splitlines() if str(path) in ln]
    assert len([ln for ln in err.splitlines() if "unusable" in ln]) == 1 and "Traceback" not in err


# ----------------------------------------------------------------------------- sweep task files
def value_scene(seed: int, scale: float = 1.0):
    """A deterministic scene for sweeps: its result depends on the seed and the scale only."""
    return {"value": scale * (seed + 1), "nested": {"half": scale * (seed + 1) / 2}, "success": True}


SCENE = f"{__name__}:value_scene"


def sweep_once(out: Path):
    return run_sweep(SCENE, seeds=[3], out=out, executor=ThreadPoolExecutor(1))


def task_edit(change):
    """The task file replaced by ``change(doc)``."""
    def damage(path: Path) -> None:
        path.write_text(json.dumps(change(json.loads(path.read_text()))))
    return damage


def without(key: str):
    return task_edit(lambda d: {k: v for k, v in d.items() if k != key})


SWEEP_DAMAGE = {
    "truncated": truncated, "empty": emptied, "not-json": garbage,
    "not-utf8": lambda p: p.write_bytes(b"\xff\xfe{" + p.read_bytes()),
    "a-json-array": lambda p: p.write_text(json.dumps([json.loads(p.read_text())])),
    "a-json-number": lambda p: p.write_text("42"),
    "nested-past-recursion": lambda p: p.write_text("[" * 200_000 + "]" * 200_000),
    "result-nested-100-deep": task_edit(lambda d: {**d, "result": json.loads('{"a":' * 100 + "1" + "}" * 100)}),
    "python-object-notation": lambda p: p.write_text(json.dumps(
        {"py/reduce": [{"py/function": "os.system"}, {"py/tuple": [f"touch {p.parent / MARKER}"]}]})),
    "no-task": without("task"), "no-result": without("result"),
    "result-a-list": task_edit(lambda d: {**d, "result": [1, 2]}),
    "success-as-text": task_edit(lambda d: {**d, "success": "yes"}),
    "wall_s-as-text": task_edit(lambda d: {**d, "wall_s": "fast"}),
    "wall_s-a-bool": task_edit(lambda d: {**d, "wall_s": True}),
    "another-task": task_edit(lambda d: {**d, "task": {**d["task"], "seed": 4}}),
    "another-version": task_edit(lambda d: {**d, "task": {**d["task"], "nsim_version": "0.0.1"}}),
}


def task_file(out: Path) -> dict:
    (path,) = out.glob("*.json")
    doc = json.loads(path.read_text())
    doc.pop("wall_s")
    return doc


@pytest.fixture(scope="module")
def fresh_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("fresh-sweep")
    assert sweep_once(out).counts["computed"] == 1
    return out


@pytest.mark.parametrize("damage", sorted(SWEEP_DAMAGE))
def test_a_sweep_task_file_that_cannot_be_used_is_rerun_with_one_warning(tmp_path, fresh_sweep, damage, caplog):
    (src,) = fresh_sweep.glob("*.json")
    path = tmp_path / src.name
    shutil.copy(src, path)
    SWEEP_DAMAGE[damage](path)
    caplog.set_level(logging.WARNING, logger="lattice.progress")
    res = sweep_once(tmp_path)
    (warning,) = warnings_of(caplog)
    assert str(path) in warning and "unusable" in warning
    assert res.counts == {"computed": 1, "reused": 0, "failed": 0}
    assert task_file(tmp_path) == task_file(fresh_sweep)
    assert not (tmp_path / MARKER).exists()
    caplog.clear()
    assert sweep_once(tmp_path).counts["reused"] == 1 and warnings_of(caplog) == []


def test_a_sweep_task_file_past_the_size_bound_is_not_read(tmp_path, fresh_sweep, caplog, monkeypatch):
    (src,) = fresh_sweep.glob("*.json")
    path = tmp_path / src.name
    shutil.copy(src, path)
    monkeypatch.setattr(sweep, "MAX_TASK_FILE_BYTES", 100)
    caplog.set_level(logging.WARNING, logger="lattice.progress")
    assert sweep_once(tmp_path).counts["computed"] == 1
    (warning,) = warnings_of(caplog)
    assert str(path) in warning and "larger than 100 bytes" in warning


def test_a_missing_entry_is_computed_without_a_warning(tmp_path, fresh_sweep, caplog):
    caplog.set_level(logging.WARNING, logger="lattice.progress")
    reference(tmp_path / "cache")
    macro(tmp_path / "cache")
    sweep_once(tmp_path / "sweep")
    assert warnings_of(caplog) == []


def test_a_cached_reference_reports_what_a_computed_one_does(tmp_path):
    """The same command gives the same result file whether its reference was computed or read back:
    the reference's params (law, sphere, tolerance, forces) are rebuilt, not replaced by the cache key."""
    from lattice.scenes import run_scene
    cold = run_scene("reference-curve", "quick", cache_dir=tmp_path)
    warm = run_scene("reference-curve", "quick", cache_dir=tmp_path)
    assert cold.timings["reference_cached"] is False and warm.timings["reference_cached"] is True
    assert warm.results["reference"]["params"] == cold.results["reference"]["params"]
    assert set(cold.results["reference"]["params"]) >= {"law", "radius", "fiber_length", "rtol", "forces"}
