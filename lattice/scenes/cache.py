"""The scenes' result cache and calibrations: the remote reference curve and the macro box, read
from ``cache_dir`` or computed and written there (keyed by law, parameters, seeds, library version
and :data:`CACHE_EPOCH`); the reference computed beside the scene on a process pool
(:class:`ReferenceBeside`); and what NSIM calibrates a scene on (:class:`Calibrations`).
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import io
import json
import os
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import nsim_theory
from nsim_theory.atomic import write_atomic
from nsim_theory.jsonable import jsonable

from .._lib.memory import freed_memory_kept
from .._lib.pool import process_pool
from .._lib.progress import log
from ..nsim import (MacroRheology, RealisationRule, Reference3D, calibrate_3d, macro_rheology,
                    reference_curve, theory_reference)
from ..solve import backends

__all__ = ["CACHE_EPOCH", "reference_rule", "cached_reference", "ReferenceBeside", "cached_macro", "Calibrations",
           "scene_calibrations"]

#: The version of the cached numbers, part of every cache key: bump it with any change that alters
#: what the minimiser, the probes, the reference curve or the macro box return for the same inputs,
#: so that a result cached by code that computed other numbers is recomputed, not reused.
CACHE_EPOCH = 5


def _cache_key(kind: str, payload: dict) -> str:
    text = json.dumps(jsonable({**payload, "cache_epoch": CACHE_EPOCH,
                                "library_version": nsim_theory.__version__}), sort_keys=True)
    return f"{kind}-{hashlib.sha1(text.encode()).hexdigest()[:16]}"


def reference_rule(p: dict):
    """The preset's realisation rule: ``reference_target`` > 0 stops adding realisations at a
    force once the standard error of ln k_nl is below it (``realisations`` the maximum);
    0 or absent: every realisation runs every force (the paper's fixed count)."""
    target = float(p.get("reference_target", 0.0) or 0.0)
    return RealisationRule(target) if target > 0 else None


def _reference_cache(law, radius, fiber_length, seeds, cache_dir, rule) -> tuple[dict, Path | None]:
    """The reference's cache payload and file (None without a cache)."""
    payload = {"law": str(law.f), "radius": float(radius), "fiber_length": fiber_length, "seeds": list(seeds)}
    if rule is not None:        # fixed-count and adaptive references are cached apart
        payload["rule"] = rule.to_dict(len(seeds))
    return payload, None if cache_dir is None else Path(cache_dir) / (_cache_key("reference", payload) + ".npz")


def cached_reference(law, radius, fiber_length, seeds, cache_dir, timings, workers=1, rule=None, pool=None):
    """The reference curve from the cache, else computed (its realisations on ``pool``, or on a
    spawn pool of ``workers`` processes when > 1) and cached."""
    payload, path = _reference_cache(law, radius, fiber_length, seeds, cache_dir, rule)
    t0 = time.perf_counter()
    log.info("reference curve R = %g, L_f = %s, %d seeds: %s", radius, fiber_length, len(seeds),
             f"read from {path}" if path is not None and path.exists() else
             f"computing on {workers} process{'es' if workers > 1 else ''}")
    if path is not None and path.exists():
        with np.load(path) as z:
            ref = Reference3D.from_arrays(dict(z), payload)
        timings["reference_s"] = round(time.perf_counter() - t0, 3)
        timings["reference_cached"] = True
        return ref
    if pool is not None:
        ref = reference_curve(law, radius, fiber_length, seeds, executor=pool, rule=rule, batch=workers)
    elif workers > 1:
        with _reference_pool(workers) as own:
            ref = reference_curve(law, radius, fiber_length, seeds, executor=own, rule=rule, batch=workers)
    else:
        ref = reference_curve(law, radius, fiber_length, seeds, rule=rule)
    timings["reference_workers"] = int(workers)
    if path is not None:
        _save_npz(path, ref.arrays())
    timings["reference_s"] = round(time.perf_counter() - t0, 3)
    timings["reference_cached"] = False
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
        _, path = _reference_cache(law, radius, fiber_length, seeds, cache_dir, rule)
        if workers > 1 and not (path is not None and path.exists()):
            self._pool = _reference_pool(workers)
            backends()          # loads MKL (PARDISO) now: threadpoolctl limits only what is loaded
            self._limits = threadpool_limits(limits=max(1, (os.cpu_count() or 1) - workers))
            self._thread = cf.ThreadPoolExecutor(1, thread_name_prefix="nsim-reference")
            self._future = self._thread.submit(cached_reference, *self._args, pool=self._pool)
            timings["reference_beside"] = True
            log.info("reference curve: the macro box and the scene go on beside it in this process")
        else:
            self._value = cached_reference(*self._args)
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


def cached_macro(law, n, fiber_length, strains, geometry, seed, cache_dir, timings, key="macro"):
    """The macro box (:func:`lattice.nsim.macro_rheology` over ``strains`` strains up to 0.46) from
    the cache, else computed and cached; ``timings`` gets ``{key}_s`` and ``{key}_cached``."""
    g = np.geomspace(1e-5, 0.46, int(strains))
    payload = {"law": str(law.f), "n": int(n), "fiber_length": fiber_length, "strains": int(strains),
               "geometry": geometry, "seed": int(seed)}
    t0 = time.perf_counter()
    base = None if cache_dir is None else Path(cache_dir) / _cache_key(f"macro-{geometry}", payload)
    if base is not None and base.with_suffix(".npz").exists() and base.with_suffix(".json").exists():
        with np.load(base.with_suffix(".npz")) as z:
            mac = MacroRheology.from_arrays(dict(z), json.loads(base.with_suffix(".json").read_text()))
        timings[f"{key}_s"] = round(time.perf_counter() - t0, 3)
        timings[f"{key}_cached"] = True
        return mac
    log.info("macro box %d^3 %s, L_f = %s, %d strains: computing", n, geometry, fiber_length, int(strains))
    mac = macro_rheology(law, n, geometry, strains=g, fiber_length=fiber_length, seed=seed)
    if base is not None:
        _save_npz(base.with_suffix(".npz"), mac.arrays())
        write_atomic(base.with_suffix(".json"), json.dumps(jsonable(mac.to_dict())))
    timings[f"{key}_s"] = round(time.perf_counter() - t0, 3)
    timings[f"{key}_cached"] = False
    return mac


def _save_npz(path: Path, arrays: dict) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_atomic(path, buf.getvalue())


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
