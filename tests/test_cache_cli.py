"""``nsim cache info | clear``: every cache listed by kind, only a cache's own files removed."""

import json
import os
import time

import pytest

from nsim_theory import shape_cache
from nsim_theory.cli import main


@pytest.fixture
def caches(tmp_path, monkeypatch):
    sym, scenes = tmp_path / "sym", tmp_path / "scenes"
    current = sym / shape_cache.fingerprint()
    old = sym / "0123456789abcdef"
    for folder in (current, old, scenes):
        folder.mkdir(parents=True)
    files = {"fresh": current / ("rewrites-" + "a" * 64 + ".json"),
             "other_version": old / ("taylor-" + "b" * 64 + ".json"),
             "pickle": current / ("closed-" + "c" * 64 + ".pickle"),
             "reference": scenes / "reference-1e3407fe0dfa196b.npz",
             "macro": scenes / "macro-isotropic-77d38208ff206fa5.json",
             "not_ours_sym": sym / "notes.txt", "not_ours_scene": scenes / "my-data.npz"}
    for path in files.values():
        path.write_bytes(b"x" * 10)
    week = time.time() - 7 * 86400
    os.utime(files["reference"], (week, week))
    monkeypatch.setenv("NSIM_CACHE_DIR", str(sym))
    monkeypatch.setenv("NSIM_CACHE", str(scenes))
    return files


def _json(capsys, argv):
    capsys.readouterr()
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_info_lists_each_cache_by_kind(caches, capsys):
    info = {d["name"]: d for d in _json(capsys, ["cache", "info", "--json"])}
    assert info["symbolic"]["entries"] == 3 and info["symbolic"]["stale_entries"] == 2
    assert set(info["symbolic"]["kinds"]) == {"rewrites", "taylor", "closed (pickle, never read)"}
    assert info["scenes"]["entries"] == 2 and set(info["scenes"]["kinds"]) == {"reference", "macro"}
    assert info["scenes"]["bytes"] == 20


def test_clear_removes_only_what_was_asked_and_only_the_caches_own_files(caches, capsys):
    assert _json(capsys, ["cache", "clear", "--stale", "--dry-run", "--json"])[1]["entries"] == 2
    assert all(p.exists() for p in caches.values())
    _json(capsys, ["cache", "clear", "--stale", "--json"])
    assert not caches["other_version"].exists() and not caches["pickle"].exists()
    assert not caches["other_version"].parent.exists()            # the emptied version folder goes too
    assert caches["fresh"].exists() and caches["reference"].exists()
    done = {d["name"]: d for d in _json(capsys, ["cache", "clear", "--older-than", "1", "--json"])}
    assert done["scenes"]["entries"] == 1 and not caches["reference"].exists() and caches["macro"].exists()
    _json(capsys, ["cache", "clear", "--json"])
    assert not caches["fresh"].exists() and not caches["macro"].exists()
    assert caches["not_ours_sym"].exists() and caches["not_ours_scene"].exists()


@pytest.mark.parametrize("argv, message", [
    (["cache", "clear", "--only", "nope"], "unknown cache 'nope'"),
    (["cache", "clear", "--older-than", "-1"], "--older-than must be"),
    (["cache", "clear", "--older-than", "nan"], "--older-than must be"),
])
def test_bad_requests_are_one_line(caches, capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and all(p.exists() for p in caches.values())
