"""A scene run's record: what a 3D verdict is computed from, stored so it can be recomputed.

A record is two files in ``<folder>/<scene>/<preset>/``: ``seed-<s>.json`` (the run's summary,
:meth:`SceneRun.to_dict`, with the command, library version and cache epoch that made it) and
``seed-<s>.npz`` (the per-probe arrays, compressed). Both are store entries
(:mod:`lattice._lib.store`): a header naming the scene, preset and seed, a checksum, no pickles,
bounded sizes; a damaged or foreign file is refused with one line naming it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from nsim_theory.errors import DataError
from nsim_theory.jsonable import jsonable

from .._lib.store import EntryError, read_json_entry, read_npz_entry, write_json_entry, write_npz_entry
from .cache import CACHE_EPOCH
from .results import SceneRun

__all__ = ["RECORD_SCHEMA", "SceneRecord", "record_paths", "write_record", "read_record", "read_records"]

#: the layout of a record's two files; a reader refuses any other
RECORD_SCHEMA = 1
_KIND_SUMMARY, _KIND_ARRAYS = "scene-record-summary", "scene-record-arrays"


@dataclass(frozen=True, repr=False)
class SceneRecord:
    """One stored scene run: its summary (``summary["params"]``, the results, ``command``,
    ``library_version``, ``cache_epoch``) and its per-probe arrays."""

    scene: str
    preset: str
    seed: int
    summary: dict
    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    def __repr__(self) -> str:
        return f"SceneRecord({self.scene!r}, {self.preset!r}, seed={self.seed}, arrays={len(self.arrays)})"


def _key(scene: str, preset: str, seed: int) -> dict:
    return {"scene": scene, "preset": preset, "seed": int(seed)}


def record_paths(folder: str | Path, scene: str, preset: str, seed: int) -> tuple[Path, Path]:
    """The (summary, arrays) files of one record under ``folder``."""
    base = Path(folder) / scene / preset / f"seed-{int(seed)}"
    return base.with_suffix(".json"), base.with_suffix(".npz")


def write_record(run: SceneRun, folder: str | Path, command: str) -> tuple[Path, Path]:
    """Store ``run`` under ``folder`` (atomically, one file after the other: arrays first, so a
    summary never names arrays that are not there)."""
    js, nz = record_paths(folder, run.scene, run.preset, run.seed)
    js.parent.mkdir(parents=True, exist_ok=True)
    summary = jsonable(run.to_dict())
    summary.update(command=command, cache_epoch=CACHE_EPOCH, record_schema=RECORD_SCHEMA)
    arrays = {k: np.asarray(v) for k, v in run.arrays.items()
              if np.asarray(v).dtype.kind in "biufU"}
    key = _key(run.scene, run.preset, run.seed)
    write_npz_entry(nz, _KIND_ARRAYS, RECORD_SCHEMA, key, arrays)
    write_json_entry(js, _KIND_SUMMARY, RECORD_SCHEMA, key, summary)
    return js, nz


def read_record(folder: str | Path, scene: str, preset: str, seed: int) -> SceneRecord:
    """The record of (scene, preset, seed) under ``folder``; :class:`DataError` naming the file
    and why when it is missing, damaged, or written for another run or layout."""
    key = _key(scene, preset, seed)
    js, nz = record_paths(folder, scene, preset, seed)
    try:
        summary = read_json_entry(js, _KIND_SUMMARY, RECORD_SCHEMA, key)
    except EntryError as exc:
        raise DataError(f"record {js} cannot be used: {exc}") from None
    try:
        arrays = read_npz_entry(nz, _KIND_ARRAYS, RECORD_SCHEMA, key)
    except EntryError as exc:
        raise DataError(f"record {nz} cannot be used: {exc}") from None
    if not isinstance(summary, dict):
        raise DataError(f"record {js} cannot be used: its summary is not an object")
    return SceneRecord(scene, preset, int(seed), summary, arrays)


def read_records(folder: str | Path, scene: str, preset: str) -> list[SceneRecord]:
    """Every record of ``scene`` at ``preset`` under ``folder``, by seed (empty when there is none)."""
    where = Path(folder) / scene / preset
    seeds = sorted(int(p.stem.split("-", 1)[1]) for p in where.glob("seed-*.json")
                   if p.stem.split("-", 1)[1].isdigit()) if where.is_dir() else []
    return [read_record(folder, scene, preset, s) for s in seeds]
