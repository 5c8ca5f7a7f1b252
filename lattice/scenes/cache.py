"""The scenes' result cache and calibrations: the remote reference curve and the macro box, read
from ``cache_dir`` or computed and written there (keyed by law, parameters, seeds, library version
and :data:`CACHE_EPOCH`); the reference computed beside the scene on a process pool
(:class:`ReferenceBeside`); and what NSIM calibrates a scene on (:class:`Calibrations`).

The entries are data only (:mod:`lattice._lib.store`): a reference is ``reference-<key>.npz``, a
macro box ``macro-<geometry>-<key>.npz`` (its arrays) with ``.json`` (its summary), each with its
kind, schema, key and checksum. An entry is used only after its header, its checksum and the shapes
of its arrays (against the key: seeds, the reference's forces, the box's strains) are checked;
anything else is recomputed and replaced after one warning naming the file.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import os
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import nsim_theory
from nsim_theory.jsonable import jsonable

from .._lib.memory import freed_memory_kept
from .._lib.pool import process_pool
from .._lib.progress import log
from .._lib.store import (EntryError, check_array, read_json_entry, read_npz_entry, warn_unusable,
                          write_json_entry, write_npz_entry)
from ..measure import DEFAULT_FORCES
from ..nsim import (MacroRheology, RealisationRule, Reference3D, calibrate_3d, macro_rheology,
                    reference_curve, reference_params, theory_reference)
from ..solve import backends

__all__ = ["CACHE_EPOCH", "reference_rule", "cached_reference", "ReferenceBeside", "cached_macro", "Calibrations",
           "scene_calibrations"]

#: The version of the cached numbers, part of every cache key: bump it with any change that alters
#: what the minimiser, the probes, the reference curve or the macro box return for the same inputs,
#: or how an entry is stored, so that a result cached by code that computed (or stored) it otherwise
#: is recomputed, not reused, and old and new code never write the same file.
CACHE_EPOCH = 6

#: the layout of each kind of entry (:mod:`lattice._lib.store`); a header of another schema is foreign
REFERENCE_SCHEMA = 1
MACRO_SCHEMA = 1
_STOP_REASONS = {"fixed", "target", "max", "unreached"}


def _keyed(payload: dict) -> dict:
    """What a cache key is computed from: the entry's inputs, the epoch and the library version."""
    return jsonable({**payload, "cache_epoch": CACHE_EPOCH, "library_version": nsim_theory.__version__})


def _cache_key(kind: str, payload: dict) -> str:
    text = json.dumps(_keyed(payload), sort_keys=True)
    return f"{kind}-{hashlib.sha1(text.encode()).hexdigest()[:16]}"


def _write_entry(path: Path, write, *args) -> None:
    """Write a cache entry; a cache folder that cannot be written costs the entry, not the run."""
    try:
        write(path, *args)
    except OSError as exc:
        log.warning("cache entry %s not written (%s): the result is used uncached", path, exc.strerror or exc)


def reference_rule(p: dict):
    """The preset's realisation rule: ``reference_target`` > 0 stops adding realisations at a
    force once the standard error of ln k_nl is below it (``realisations`` the maximum);
    0 or absent: every realisation runs every force (the paper's fixed count)."""
    target = float(p.get("reference_target", 0.0) or 0.0)
    return RealisationRule(target) if target > 0 else None


def _reference_cache(law, radius, fiber_length, seeds, cache_dir, rule, boundary="clamped") -> tuple[dict, Path | None]:
    """The reference's cache payload and file (None without a cache)."""
    payload = {"law": str(law.f), "radius": float(radius), "fiber_length": fiber_length, "seeds": list(seeds)}
    if rule is not None:        # fixed-count and adaptive references are cached apart
        payload["rule"] = rule.to_dict(len(seeds))
    if boundary != "clamped":   # so are the boundaries (a clamped reference keeps its key)
        payload["boundary"] = boundary
    return payload, None if cache_dir is None else Path(cache_dir) / (_cache_key("reference", payload) + ".npz")


def _reference_arrays(arrays: dict, seeds: tuple, rule) -> dict:
    """``arrays`` of a cached reference, checked against what it was keyed by (:class:`EntryError`)."""
    nf = len(DEFAULT_FORCES)
    forces = check_array(arrays, "forces", "f", (None,))
    if forces.shape != (nf,):
        raise EntryError(f"{len(forces)} forces, not the reference's {nf}")
    if not np.array_equal(forces, DEFAULT_FORCES):
        raise EntryError("forces that are not the reference's")
    used = check_array(arrays, "seeds", "iu", (None,))
    n = len(used)
    if n == 0 or tuple(int(s) for s in used) != (seeds if rule is None else seeds[:n]):
        raise EntryError("realisations of other seeds than the key's")
    shapes = {"forces": ("f", (nf,)), "k_nl": ("f", (nf,)), "log_spread": ("f", (nf,)), "log_sem": ("f", (nf,)),
              "n_curves": ("iu", (nf,)), "k_nl_each": ("f", (n, nf)), "displacements_each": ("f", (n, nf)),
              "k0_each": ("f", (n,)), "seeds": ("iu", (n,))}
    for pair in (("forces_run", "cpu_each"), ("failed_seeds", "failed_errors")):
        if (pair[0] in arrays) != (pair[1] in arrays):
            raise EntryError(f"array {pair[0]!r} or {pair[1]!r} without the other")
    if "stop_reason" in arrays:
        shapes["stop_reason"] = ("U", (nf,))
    if "forces_run" in arrays:
        shapes.update(forces_run=("iu", (n,)), cpu_each=("f", (n,)))
    if "failed_seeds" in arrays:
        m = len(arrays["failed_seeds"])
        shapes.update(failed_seeds=("iu", (m,)), failed_errors=("U", (m,)))
    extra = sorted(set(arrays) - set(shapes))
    if extra:
        raise EntryError(f"unexpected arrays {', '.join(map(repr, extra[:3]))}")
    for name, (kinds, shape) in shapes.items():
        check_array(arrays, name, kinds, shape)
    if "stop_reason" in arrays and not set(arrays["stop_reason"].tolist()) <= _STOP_REASONS:
        raise EntryError("unknown stop reasons")
    if "failed_seeds" in arrays and not set(arrays["failed_seeds"].tolist()) <= set(used.tolist()):
        raise EntryError("failed seeds that are not among its seeds")
    return arrays


def _read_reference(path: Path | None, payload: dict, seeds: tuple, rule) -> Reference3D | None:
    """The cached reference in ``path``; None if there is none, or (after one warning) if it is unusable."""
    if path is None or not path.exists():
        return None
    try:
        arrays = _reference_arrays(read_npz_entry(path, "reference", REFERENCE_SCHEMA, _keyed(payload)),
                                   tuple(seeds), rule)
        return Reference3D.from_arrays(arrays, reference_params(payload["law"], payload["radius"],
                                                                payload["fiber_length"], rule=rule, n_seeds=len(seeds),
                                                                boundary=payload.get("boundary", "clamped")))
    except EntryError as exc:
        warn_unusable(path, exc)
        return None


def cached_reference(law, radius, fiber_length, seeds, cache_dir, timings, workers=1, rule=None, pool=None,
                     boundary="clamped"):
    """The reference curve from the cache, else computed (its realisations on ``pool``, or on a
    spawn pool of ``workers`` processes when > 1) and cached; ``boundary``: its shell
    (:data:`lattice.nsim.BOUNDARIES`)."""
    payload, path = _reference_cache(law, radius, fiber_length, seeds, cache_dir, rule, boundary)
    t0 = time.perf_counter()
    ref = _read_reference(path, payload, seeds, rule)
    if ref is not None:
        log.info("reference curve R = %g, L_f = %s, %d seeds: read from %s", radius, fiber_length, len(seeds), path)
        _reference_timings(timings, t0, True)
        return ref
    return _computed_reference(law, radius, fiber_length, seeds, rule, payload, path, timings, t0, workers, pool)


def _reference_timings(timings: dict, t0: float, cached: bool) -> None:
    timings["reference_s"] = round(time.perf_counter() - t0, 3)
    timings["reference_cached"] = cached


def _computed_reference(law, radius, fiber_length, seeds, rule, payload, path, timings, t0, workers=1, pool=None):
    """The reference curve computed (on ``pool``, or a spawn pool of ``workers`` > 1) and cached in ``path``."""
    log.info("reference curve R = %g, L_f = %s, %d seeds: computing on %d process%s", radius, fiber_length,
             len(seeds), workers, "es" if workers > 1 else "")
    boundary = payload.get("boundary", "clamped")
    if pool is not None:
        ref = reference_curve(law, radius, fiber_length, seeds, executor=pool, rule=rule, batch=workers,
                              boundary=boundary)
    elif workers > 1:
        with _reference_pool(workers) as own:
            ref = reference_curve(law, radius, fiber_length, seeds, executor=own, rule=rule, batch=workers,
                                  boundary=boundary)
    else:
        ref = reference_curve(law, radius, fiber_length, seeds, rule=rule, boundary=boundary)
    timings["reference_workers"] = int(workers)
    if path is not None:
        _write_entry(path, write_npz_entry, "reference", REFERENCE_SCHEMA, _keyed(payload), ref.arrays())
    _reference_timings(timings, t0, False)
    return ref


def _reference_pool(workers: int):
    return process_pool(workers, 1, keep_freed=freed_memory_kept())


class ReferenceBeside:
    """A scene's remote reference curve, read from the cache or computed, as a context manager.

    With ``workers`` > 1 and no cached curve, its realisations run on a process pool of
    ``workers`` driven from a background thread, while the caller goes on in the main process
    with what does not need the curve (the macro box, relaxing and probing the scene), so that no
    core idles while the reference runs. :meth:`result` waits for the curve
    (``timings["reference_wait_s"]``). Otherwise the curve is read or computed at once. Leaving
    the block on an error waits for the running reference so that it is cached (a rerun then
    starts from it; Ctrl-C stops it); on Ctrl-C, or
    when that wait is interrupted, the pool's workers are terminated. While the workers run, this
    process's BLAS/OpenMP/MKL pools (PARDISO's probes) are limited to the cores the workers leave,
    at least one: MKL's default of every core would put 4 threads on 2 cores beside 2 workers.
    """

    def __init__(self, law, radius, fiber_length, seeds, cache_dir, timings: dict, workers: int = 1, rule=None):
        self._args = (law, radius, fiber_length, tuple(seeds), cache_dir, timings, int(workers), rule)
        self._timings = timings
        self._value = None
        self._future = None
        self._limits = None

    def __enter__(self) -> "ReferenceBeside":
        law, radius, fiber_length, seeds, cache_dir, timings, workers, rule = self._args
        payload, path = _reference_cache(law, radius, fiber_length, seeds, cache_dir, rule)
        t0 = time.perf_counter()
        self._value = _read_reference(path, payload, seeds, rule)
        if self._value is not None:
            log.info("reference curve R = %g, L_f = %s, %d seeds: read from %s", radius, fiber_length,
                     len(seeds), path)
            _reference_timings(timings, t0, True)
        elif workers > 1:
            self._pool = _reference_pool(workers)
            backends()          # loads MKL (PARDISO) now: threadpoolctl limits only what is loaded
            self._limits = threadpool_limits(limits=max(1, (os.cpu_count() or 1) - workers))
            self._thread = cf.ThreadPoolExecutor(1, thread_name_prefix="nsim-reference")
            self._future = self._thread.submit(_computed_reference, law, radius, fiber_length, seeds, rule, payload,
                                               path, timings, t0, workers, self._pool)
            timings["reference_beside"] = True
            log.info("reference curve: the macro box and the scene go on beside it in this process")
        else:
            self._value = _computed_reference(law, radius, fiber_length, seeds, rule, payload, path, timings, t0)
        return self

    def result(self):
        """The reference curve (:class:`lattice.nsim.Reference3D`), waiting for it if need be."""
        if self._future is None:
            return self._value
        t0 = time.perf_counter()
        if not self._future.done():
            log.info("waiting for the reference curve")
        ref = self._future.result()
        self._timings["reference_wait_s"] = round(time.perf_counter() - t0, 3)
        self._unlimit()
        return ref

    def _unlimit(self) -> None:
        if self._limits is not None:
            self._limits.restore_original_limits()
            self._limits = None

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._future is None:
            return False
        try:
            if exc_type is not None and not issubclass(exc_type, KeyboardInterrupt) and not self._future.done():
                log.warning("%s: %s -- finishing the reference curve so that it is cached (Ctrl-C stops it)",
                            exc_type.__name__, exc)
                try:
                    self._future.result()
                except Exception as ref_exc:       # noqa: BLE001 -- the scene's error is the one raised
                    log.warning("the reference curve failed too: %s: %s", type(ref_exc).__name__, ref_exc)
        finally:
            if not self._future.done():            # Ctrl-C, here or in the scene
                self._terminate()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._thread.shutdown(wait=True)
            self._unlimit()
        return False

    def _terminate(self) -> None:
        stop = getattr(self._pool, "terminate_workers", None)     # Python >= 3.14
        if stop is not None:
            stop()
            return
        for proc in list((getattr(self._pool, "_processes", None) or {}).values()):
            proc.terminate()


def _read_macro(base: Path | None, payload: dict, strains: np.ndarray, geometry: str) -> MacroRheology | None:
    """The cached macro box at ``base`` (``.npz`` and ``.json``); None if there is none, or (after
    one warning naming the first file at fault) if it is unusable."""
    if base is None:
        return None
    npz, doc = base.with_suffix(".npz"), base.with_suffix(".json")
    if not (npz.exists() or doc.exists()):
        return None
    key, n = _keyed(payload), len(strains)
    try:
        arrays = read_npz_entry(npz, "macro-arrays", MACRO_SCHEMA, key)
        if set(arrays) != {"strains", "stress", "stress_tensors", "converged"}:
            raise EntryError(f"arrays {', '.join(sorted(arrays))[:80]}, not the box's")
        for name, kinds, shape in (("strains", "f", (n,)), ("stress", "f", (n,)),
                                   ("stress_tensors", "f", (n, 3, 3)), ("converged", "b", (n,))):
            check_array(arrays, name, kinds, shape)
        if not np.array_equal(arrays["strains"], strains):
            raise EntryError("strains that are not the key's")
    except EntryError as exc:
        warn_unusable(npz, exc)
        return None
    try:
        summary = _macro_summary(read_json_entry(doc, "macro-summary", MACRO_SCHEMA, key), geometry)
    except EntryError as exc:
        warn_unusable(doc, exc)
        return None
    return MacroRheology.from_arrays(arrays, summary)


def _macro_summary(summary, geometry: str) -> dict:
    """A cached macro box's summary, checked to hold what :meth:`MacroRheology.from_arrays` reads."""
    def number(v):          # None stands for a non-finite value (jsonable)
        return v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))

    if not isinstance(summary, dict):
        raise EntryError("a summary that is not a JSON object")
    if summary.get("geometry") != geometry:
        raise EntryError(f"a box of geometry {str(summary.get('geometry'))[:30]!r}, not {geometry!r}")
    checks = {"max_relative_residual": number, "max_local_residual": number, "wall_s": number,
              "nodes": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
              "bonds": lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0,
              "params": lambda v: isinstance(v, dict),
              "failures": lambda v: isinstance(v, list) and all(isinstance(f, str) for f in v)}
    for name, ok in checks.items():
        if name not in summary or not ok(summary[name]):
            raise EntryError(f"summary field {name!r} missing or of the wrong type")
    return summary


def cached_macro(law, n, fiber_length, strains, geometry, seed, cache_dir, timings, key="macro"):
    """The macro box (:func:`lattice.nsim.macro_rheology` over ``strains`` strains up to 0.46) from
    the cache, else computed and cached; ``timings`` gets ``{key}_s`` and ``{key}_cached``."""
    g = np.geomspace(1e-5, 0.46, int(strains))
    payload = {"law": str(law.f), "n": int(n), "fiber_length": fiber_length, "strains": int(strains),
               "geometry": geometry, "seed": int(seed)}
    t0 = time.perf_counter()
    base = None if cache_dir is None else Path(cache_dir) / _cache_key(f"macro-{geometry}", payload)
    mac = _read_macro(base, payload, g, geometry)
    if mac is not None:
        timings[f"{key}_s"] = round(time.perf_counter() - t0, 3)
        timings[f"{key}_cached"] = True
        return mac
    log.info("macro box %d^3 %s, L_f = %s, %d strains: computing", n, geometry, fiber_length, int(strains))
    mac = macro_rheology(law, n, geometry, strains=g, fiber_length=fiber_length, seed=seed)
    if base is not None:
        _write_entry(base.with_suffix(".npz"), write_npz_entry, "macro-arrays", MACRO_SCHEMA, _keyed(payload),
                     mac.arrays())
        _write_entry(base.with_suffix(".json"), write_json_entry, "macro-summary", MACRO_SCHEMA, _keyed(payload),
                     jsonable(mac.to_dict()))
    timings[f"{key}_s"] = round(time.perf_counter() - t0, 3)
    timings[f"{key}_cached"] = False
    return mac


class Calibrations:
    """What NSIM calibrates a scene on: the remote reference (possibly still computing beside
    the caller, :class:`ReferenceBeside`) and the isotropic macro box. :meth:`result` gives
    ``(reference, macro box, calibration, the theory route's calibration)``."""

    def __init__(self, law, reference: ReferenceBeside, macro):
        self.law, self.reference, self.macro = law, reference, macro

    def result(self) -> tuple:
        ref = self.reference.result()
        return (ref, self.macro, calibrate_3d(ref, self.macro),
                calibrate_3d(theory_reference(self.law, ref.k0), self.macro))


@contextmanager
def scene_calibrations(law, p, seed, cache_dir, timings, workers=1):
    """The scene's :class:`Calibrations`: the reference starts (beside the caller with
    ``workers`` > 1), the macro box is computed, then the block runs the scene and asks for
    :meth:`Calibrations.result` when it needs NSIM."""
    seeds = tuple(range(1000, 1000 + int(p["realisations"])))
    with ReferenceBeside(law, p.get("reference_radius", p.get("radius")), p["fiber_length"], seeds, cache_dir,
                         timings, workers, reference_rule(p)) as ref:
        mac = cached_macro(law, p["box"], p["fiber_length"], p["strains"], "isotropic", 0, cache_dir, timings)
        yield Calibrations(law, ref, mac)
