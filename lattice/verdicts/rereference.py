"""The 3D verdicts with another remote reference: NSIM recomputed at the stored probes of the cell
scenes against a reference curve of another size (or boundary), everything else as stored.

A scene's verdict rests on its reference k_nl(F): F_eff is read from it at each probe's k_lin and
the factor a of Eq. 1 is calibrated against it. The clamped sphere of the reference is finite, and
its strong-regime k_nl falls with its radius; swapping the reference while keeping the scene's
probes, true stresses and macro box shows which verdicts follow the reference's size. The
probes' k_lin, the true stress and the linear control do not depend on the reference, so
nothing is re-simulated: only NSIM's inference runs again, with the same functions a scene uses.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Iterable

import numpy as np

from nsim_theory.errors import DataError
from nsim_theory.inference import MacroCurve, macro_modulus

from ..nsim import Reference3D, calibrate_3d, infer_probes
from ..scenes import SceneRecord, read_record
from .core import REGISTRY, SceneVerdict, records_of

__all__ = ["REREFERENCED_SCENES", "reference_of_record", "macro_of_record", "mismatch", "with_reference",
           "reference_label", "read_reference_record", "rereferenced_ids", "judge_with_reference"]

#: the scenes whose probes NSIM answers against the remote reference (their claims move with it)
REREFERENCED_SCENES = ("pinned-sphere", "ellipsoid-cell")
#: what must agree between a scene and a reference put in place of its own
_MATCHED = ("law", "fiber_length")


def reference_of_record(rec: SceneRecord) -> Reference3D:
    """The reference curve stored in a ``reference-curve`` record."""
    if rec.scene != "reference-curve":
        raise DataError(f"a reference is read from a reference-curve record, got {rec.scene!r}")
    arrays = {k.removeprefix("reference_"): v for k, v in rec.arrays.items() if k.startswith("reference_")}
    try:
        return Reference3D.from_arrays(arrays, dict(rec.summary["params"]), float(rec.summary.get("wall_s", 0.0)))
    except KeyError as exc:
        raise DataError(f"the reference-curve record (preset {rec.preset}, seed {rec.seed}) lacks "
                        f"the array reference_{exc.args[0]}") from None


def reference_label(rec: SceneRecord, *, short: bool = False) -> str:
    """A name of a reference record: its radius, realisations and boundary; ``short``: its radius,
    and its boundary when the shell is not clamped (a column head)."""
    p = rec.summary["params"]
    boundary = p.get("boundary", "clamped")
    if short:
        return f"R = {float(p['radius']):g}" + ("" if boundary == "clamped" else f", {boundary}")
    n = len(rec.arrays.get("reference_seeds", ()))
    return f"R = {float(p['radius']):g}, {n} realisations, {boundary} shell"


def mismatch(records: dict, reference: SceneRecord) -> str | None:
    """Why ``reference`` cannot stand in for the remote reference of the cell scenes among
    ``records`` (a scene of another law or fibre length), or None when it can."""
    params = reference.summary["params"]
    for scene in REREFERENCED_SCENES:
        for rec in records_of(records, scene):
            for key in _MATCHED:
                ours, theirs = rec.summary["params"].get(key), params.get(key)
                if ours != theirs:
                    return (f"{scene} seed {rec.seed} has {key} = {ours!r}, the reference "
                            f"{reference_label(reference)} {key} = {theirs!r}")
    return None


def macro_of_record(rec: SceneRecord, geometry: str = "isotropic") -> MacroCurve:
    """The bulk K(σ) curve of a ``macro-calibration`` record's ``geometry`` box, by the same
    smoothing spline a scene's calibration uses."""
    strain, stress = rec.arrays.get(f"{geometry}_strain"), rec.arrays.get(f"{geometry}_stress")
    if strain is None or stress is None:
        raise DataError(f"the macro-calibration record (preset {rec.preset}) has no {geometry} box")
    ok = np.isfinite(stress) & (stress > 0)
    return macro_modulus(np.asarray(strain)[ok], np.asarray(stress)[ok])


def with_reference(records: dict, reference: SceneRecord) -> dict:
    """``records`` (scene -> records of one preset) with NSIM at the cell scenes' probes
    recomputed against ``reference`` (a reference-curve record) and calibrated on the preset's
    own macro box (the ``macro-calibration`` record of seed 0, the box every scene of a preset
    calibrates on), and the reference-curve records replaced by ``reference``. Scenes other than
    :data:`REREFERENCED_SCENES` are left out: their verdicts rest on references of another law.

    A :class:`DataError` if the records hold no macro box, or if the reference was computed for
    another law or fibre length than a scene's (:func:`mismatch`)."""
    ref = reference_of_record(reference)
    why = mismatch(records, reference)
    if why:
        raise DataError(why)
    macros = [r for r in records_of(records, "macro-calibration") if r.seed == 0]
    if not macros:
        raise DataError("re-referencing needs the preset's macro-calibration record of seed 0 (the scenes' "
                        "calibration box); none among the records")
    calibration = calibrate_3d(ref, macro_of_record(macros[0]))
    if not calibration.success:
        raise DataError(f"the reference {reference_label(reference)} cannot be calibrated on the preset's "
                        f"box: {calibration.message}")
    out: dict = {"reference-curve": [reference]}
    for scene in REREFERENCED_SCENES:
        recs = [_reinferred(rec, ref, calibration) for rec in records_of(records, scene)]
        if recs:
            out[scene] = recs
    return out


def _reinferred(rec: SceneRecord, ref: Reference3D, calibration) -> SceneRecord:
    a = rec.arrays
    probes = infer_probes(a["probe_r"], a["probe_k_lin"], a["probe_sigma_true"], ref, calibration)
    arrays = dict(a, probe_sigma_nsim=probes.sigma_nsim, probe_sigma_low=probes.sigma_low,
                  probe_sigma_high=probes.sigma_high, probe_feff=probes.feff,
                  probe_flag=np.asarray(probes.flag).astype(str))
    summary = dict(rec.summary, k0=ref.k0, k0_err=ref.k0_err, calibration_a=calibration.a_Pa_per_pN)
    return replace(rec, summary=summary, arrays=arrays)


def read_reference_record(path: str | Path) -> SceneRecord:
    """The reference-curve record stored at ``path`` (``ROOT/reference-curve/PRESET/seed-S.json``)."""
    p = Path(path)
    if p.suffix != ".json" or p.parent.parent.name != "reference-curve" or not p.stem.startswith("seed-"):
        raise DataError(f"--reference-record {path}: give a reference-curve record's JSON file "
                        f"(ROOT/reference-curve/PRESET/seed-S.json)")
    try:
        seed = int(p.stem.removeprefix("seed-"))
    except ValueError:
        raise DataError(f"--reference-record {path}: {p.name} is not seed-S.json") from None
    return read_record(p.parent.parent.parent, "reference-curve", p.parent.name, seed)


def rereferenced_ids(ids: Iterable[str] | None = None) -> list[str]:
    """The claims (of ``ids``, default all) that another reference can be put under: those judged
    on the cell scenes and the reference curve alone."""
    allowed = {*REREFERENCED_SCENES, "reference-curve"}
    return [c for c in (ids if ids is not None else REGISTRY) if set(REGISTRY[c].scenes) <= allowed]


def judge_with_reference(records: dict, preset: str, reference: SceneRecord,
                         ids: Iterable[str] | None = None) -> list[SceneVerdict]:
    """The claims of :func:`rereferenced_ids` judged on ``records`` with NSIM against ``reference``
    (:func:`with_reference`); each verdict names the reference it was judged against."""
    moved = with_reference(records, reference)
    label = reference_label(reference)
    return [replace(REGISTRY[c].judge(moved, preset), reference=label) for c in rereferenced_ids(ids)]
