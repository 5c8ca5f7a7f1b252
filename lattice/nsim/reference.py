"""The remote reference k_nl(F) of SI §2 (Fig. 3b, SI Fig. 7b): an unstressed network, the probe at
the node nearest the centre, 22 forces from 1e-2 to 1e5, k_nl by a log-log spline, averaged over
realisations as a geometric mean with its spread; k0 by linear response.

:func:`reference_realisation` computes one realisation, :func:`reference_curve` combines them into a
:class:`Reference3D`, either over a fixed set of seeds or adaptively by a :class:`RealisationRule`.
Lattice units throughout (spring rest length 1, forces in the units of f).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from nsim_theory import Law, as_law
from nsim_theory.errors import DomainError
from nsim_theory.inference import ReferenceCurve, isotonic_increasing

from .._lib.progress import log
from ..measure import (DEFAULT_FORCES, CurveTracer, exterior_probe, force_displacement_curve, linear_stiffness,
                       network_elastic_constants, nonlinear_zone, unit_force_field)
from ..network import AXIS_111, SpringEnergy, cubic_green, fcc_box, fcc_sphere
from ..network.green import CubicConstants
from .records import json_float, json_floats

__all__ = ["Reference3D", "reference_curve", "reference_params", "reference_realisation", "RealisationRule",
           "BOUNDARIES", "EXTERIOR_LINEAR_LEVEL", "exterior_constants"]

#: the reference sphere's shell: ``clamped`` at rest (the paper's), or ``exterior``: held where an
#: unbounded linear medium of the network's own elastic constants puts it under the probe's force
#: (:mod:`lattice.measure.exterior`), so the sphere stands in for an infinite gel while the strains
#: at its shell stay linear
BOUNDARIES = ("clamped", "exterior")
#: an exterior reference stops at the first force whose equilibrium has a bond within two
#: spacings of the shell stiffened (or softened) by this factor: the medium outside is then no
#: longer linear, and the forces from there on are left unreached
EXTERIOR_LINEAR_LEVEL = 1.1


@dataclass(frozen=True, repr=False)
class Reference3D:
    """The remote reference k_nl(F) over realisations (SI §2, Fig. 3b, SI Fig. 7b).

    ``k_nl`` is the geometric mean over the realisations that reached each force, made
    non-decreasing (isotonic in log) so it can be inverted; ``log_spread`` the standard
    deviation of ln k_nl over realisations, ``log_sem`` that of the mean. ``k0`` is the mean
    linear-response stiffness at the probe, ``k0_spread`` its standard deviation.
    """

    forces: np.ndarray
    k_nl: np.ndarray
    log_spread: np.ndarray
    log_sem: np.ndarray
    n_curves: np.ndarray
    k0: float
    k0_err: float
    k0_spread: float
    k_nl_each: np.ndarray            # (realisations, forces), NaN where not reached
    displacements_each: np.ndarray   # (realisations, forces)
    k0_each: np.ndarray
    seeds: tuple[int, ...]
    params: dict
    wall_s: float
    #: per force, why no further realisation was run there: "fixed" (fixed-count mode),
    #: "target" (standard error at or below the rule's target), "max" (every seed used),
    #: "unreached" (fewer than 2 realisations reached it after the rule's minimum)
    stop_reason: tuple = ()
    #: per realisation: how many of ``forces`` it ran (a prefix), and its CPU seconds
    forces_run: np.ndarray | None = None
    cpu_each: np.ndarray | None = None

    @property
    def success(self) -> bool:
        return bool(np.sum(self.n_curves >= 1) >= 4)

    @property
    def message(self) -> str:
        k0 = f"k0 = {self.k0:.5g} ± {self.k0_err:.2g} (spread {self.k0_spread:.2g})"
        failed = self.params.get("failed_realisations")
        if failed:
            k0 += (f"; {len(failed)} realisation{'s' if len(failed) > 1 else ''} failed "
                   f"(seed {failed[0]['seed']}: {failed[0]['error']})")
        rule = self.params.get("rule")
        if not rule:
            full = int(np.sum(self.n_curves == len(self.seeds)))
            return f"{len(self.seeds)} realisations, {full} of {len(self.forces)} forces reached by all; {k0}"
        reasons = {r: self.stop_reason.count(r) for r in ("target", "max", "unreached") if r in self.stop_reason}
        return (f"adaptive: {len(self.seeds)} realisations (of at most {rule['max_realisations']}), "
                f"{int(self.n_curves.min())}-{int(self.n_curves.max())} per force, standard error of "
                f"ln k_nl <= {rule['target_sem']:g} at {reasons.get('target', 0)} of {len(self.forces)} forces"
                + (f", {reasons['max']} stopped at the maximum" if reasons.get("max") else "")
                + (f", {reasons['unreached']} unreached" if reasons.get("unreached") else "") + f"; {k0}")

    def per_force(self) -> list[dict]:
        """The reference force by force: realisations used, geometric mean of k_nl (before the
        monotone fit), the monotone ``k_nl`` inverted by NSIM, the spread and standard error
        of ln k_nl, and why the count stopped there."""
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            gm = np.exp(np.nanmean(np.log(np.where(self.k_nl_each > 0, self.k_nl_each, np.nan)), axis=0))
        reasons = self.stop_reason or ("fixed",) * len(self.forces)
        return [{"force": float(f), "realisations": int(n), "geometric_mean": json_float(g), "k_nl": json_float(k),
                 "log_spread": json_float(sp), "log_sem": json_float(se), "stop": r}
                for f, n, g, k, sp, se, r in zip(self.forces, self.n_curves, gm, self.k_nl, self.log_spread,
                                                 self.log_sem, reasons)]

    def to_reference(self) -> ReferenceCurve:
        """The same curve as :class:`nsim_theory.inference.ReferenceCurve` (F = 0 gets k0),
        so the data pipeline's inversion and calibration apply unchanged. The k0 error is
        the standard error of the mean; the heterogeneity is left out (SI: NSIM applies
        where k_lin exceeds k0)."""
        ok = self.n_curves >= 1
        f = np.concatenate([[0.0], self.forces[ok]])
        k = np.concatenate([[self.k0], self.k_nl[ok]])
        sem = np.concatenate([[self.k0_err / self.k0], np.nan_to_num(self.log_sem[ok])])
        mono = np.exp(isotonic_increasing(np.log(k)))
        return ReferenceCurve(True, "ok", self.message, f, mono, np.concatenate([[0.0], np.nan_to_num(
            self.log_spread[ok])]), sem, np.concatenate([[len(self.seeds)], self.n_curves[ok]]), self.k0,
            self.k0_err, self.k0_spread, 0.0, tuple(str(s) for s in self.seeds))

    def to_dict(self) -> dict:
        return {"success": self.success, "message": self.message, "k0": self.k0, "k0_err": self.k0_err,
                "k0_spread": self.k0_spread, "seeds": list(self.seeds), "params": dict(self.params),
                "forces": self.forces.tolist(), "k_nl": json_floats(self.k_nl), "log_spread": json_floats(self.log_spread),
                "n_curves": self.n_curves.tolist(), "log_sem": json_floats(self.log_sem),
                "stop_reason": list(self.stop_reason) or None, "per_force": self.per_force(),
                "forces_run": None if self.forces_run is None else self.forces_run.tolist(),
                "cpu_each_s": None if self.cpu_each is None else json_floats(self.cpu_each),
                "wall_s": round(self.wall_s, 3)}

    def arrays(self) -> dict[str, np.ndarray]:
        out = {"forces": self.forces, "k_nl": self.k_nl, "log_spread": self.log_spread, "log_sem": self.log_sem,
               "n_curves": self.n_curves, "k_nl_each": self.k_nl_each,
               "displacements_each": self.displacements_each, "k0_each": self.k0_each,
               "seeds": np.asarray(self.seeds)}
        if self.stop_reason:
            out["stop_reason"] = np.asarray(self.stop_reason)
        if self.forces_run is not None:
            out["forces_run"], out["cpu_each"] = self.forces_run, self.cpu_each
        failed = self.params.get("failed_realisations")
        if failed:
            out["failed_seeds"] = np.array([f["seed"] for f in failed])
            out["failed_errors"] = np.array([f["error"] for f in failed])
        return out

    @classmethod
    def from_arrays(cls, arrays, params: dict, wall_s: float = 0.0) -> "Reference3D":
        """Rebuild from :meth:`arrays` (the cache)."""
        k0e = np.asarray(arrays["k0_each"], dtype=float)
        k0_ok = k0e[np.isfinite(k0e)]
        opt = {k: np.asarray(arrays[k]) for k in ("forces_run", "cpu_each") if k in arrays}
        if "failed_seeds" in arrays:
            params = dict(params, failed_realisations=[{"seed": int(s), "error": str(e)} for s, e in
                                                       zip(arrays["failed_seeds"], arrays["failed_errors"])])
        return cls(np.asarray(arrays["forces"]), np.asarray(arrays["k_nl"]), np.asarray(arrays["log_spread"]),
                   np.asarray(arrays["log_sem"]), np.asarray(arrays["n_curves"]),
                   float(np.mean(k0_ok)) if k0_ok.size else float("nan"),
                   _sem(k0_ok), _sd(k0_ok), np.asarray(arrays["k_nl_each"]), np.asarray(arrays["displacements_each"]),
                   k0e, tuple(int(s) for s in arrays["seeds"]), params, wall_s,
                   tuple(str(r) for r in arrays["stop_reason"]) if "stop_reason" in arrays else (),
                   opt.get("forces_run"), opt.get("cpu_each"))

    def __repr__(self) -> str:
        return f"Reference3D({self.message})"


def _sd(v: np.ndarray) -> float:
    return float(np.std(v, ddof=1)) if len(v) > 1 else 0.0


def _sem(v: np.ndarray) -> float:
    return _sd(v) / math.sqrt(len(v)) if len(v) > 1 else 0.0


def exterior_constants(law: Law | str, fiber_length: int | None, seed: int, **law_params: float) -> CubicConstants:
    """The cubic elastic constants at rest of the network a reference sphere is cut from, measured by
    linear response on a periodic box of the same fibre length and seed
    (:func:`lattice.measure.network_elastic_constants`). The box has ``n`` cells per side with ``2 n``
    a multiple of ``L_f + 1``, the sizes whose periodic fibres follow the open network's cutting rule
    (docs/notes/green.md), and at least 10: the perfect lattice (no fibre length) takes n = 10."""
    period = 1 if fiber_length is None else int(fiber_length) + 1
    step = period if period % 2 else period // 2
    n = step * max(1, math.ceil(10 / step))
    energy = SpringEnergy(fcc_box(n, fiber_length=fiber_length, seed=seed), law, **law_params)
    return network_elastic_constants(energy).cubic


def _check_boundary(boundary: str) -> None:
    if boundary not in BOUNDARIES:
        raise DomainError(f"boundary must be one of {', '.join(BOUNDARIES)}; got {boundary!r}")


def reference_realisation(law: Law | str, radius: float, fiber_length: int | None, seed: int, *,
                          forces=None, rtol: float = 1e-8, boundary: str = "clamped",
                          **law_params: float) -> dict:
    """One realisation of the reference: the probe at the free node nearest the centre, pushed
    along (111) (a central node has no direction towards the centre), ``forces`` applied by
    continuation (:func:`lattice.measure.force_displacement_curve`); k0 by linear response.

    A step that needs a retry is not cross-checked from rest: the curve keeps the quasi-static
    minimum either way, k_nl on the other path differs by <= 1.5e-3 (R = 16, docs/notes/lattice-runs.md)
    against a spread of ~0.15 between realisations, and at R = 25.5 that ramp costs more than
    the step itself (docs/notes/nsim3d-runs.md, "The reference curve's cost, force by force").

    ``boundary="exterior"``: the shell follows the force as an unbounded linear medium would
    (:data:`BOUNDARIES`), with the constants of :func:`exterior_constants` for this seed; k0 is
    then the probe's linear response with that boundary."""
    _check_boundary(boundary)
    c0 = time.process_time()
    net = fcc_sphere(radius, fiber_length=fiber_length, seed=seed)
    energy = SpringEnergy(net, law, **law_params)
    fixed = net.shell
    r = np.linalg.norm(net.positions, axis=1)
    r = np.where(fixed, np.inf, r)
    node = int(np.argmin(r))
    fs = np.asarray(DEFAULT_FORCES if forces is None else forces, dtype=float)
    if boundary == "clamped":
        k0 = float(linear_stiffness(energy, net.positions, fixed, [node], AXIS_111).k[0])
        curve = force_displacement_curve(energy, net.positions, fixed, node, AXIS_111, forces=fs, rtol=rtol,
                                         cross_check=False)
        k, u, wall, linear_to = np.where(curve.k_nl_valid, curve.k_nl, np.nan), curve.displacements, curve.wall_s, None
    else:
        constants = exterior_constants(law, fiber_length, seed, **law_params)
        shell = unit_force_field(net.positions, node, AXIS_111, lambda d: cubic_green(d, constants), rows=fixed)
        probe = exterior_probe(energy, net.positions, fixed, node, AXIS_111, shell)
        k0 = probe.k0
        k, u, wall, linear_to = _exterior_curve(energy, net.positions, fixed, node, probe.field, fs, rtol)
    out = {"seed": int(seed), "k0": k0, "k_nl": k, "displacements": u, "forces": fs, "node": node, "wall_s": wall,
           "cpu_s": time.process_time() - c0}
    if linear_to is not None:
        out["exterior_linear_to"] = linear_to
    return out


def _exterior_curve(energy, x, fixed, node, field, forces, rtol):
    """k_nl(F) with the shell on the exterior ``field``, force by force while the bonds near the
    shell stay within :data:`EXTERIOR_LINEAR_LEVEL` of k0; (k_nl, displacements, wall seconds, the
    largest force kept) with NaN at the forces not kept."""
    t0 = time.perf_counter()
    tracer = CurveTracer(energy, x, fixed, node, AXIS_111, rtol=rtol, retry=True, cross_check=False,
                         boundary_field=field)
    kept = 0
    for f in forces:
        tracer.run([f])
        if not tracer.rows[-1]["success"]:
            break
        zone = nonlinear_zone(energy, tracer.state, x[node], level=EXTERIOR_LINEAR_LEVEL, softened=True)
        if zone.reaches_boundary:
            break
        kept += 1
    k = np.full(len(forces), np.nan)
    u = np.full(len(forces), np.nan)
    if kept:
        tracer.rows = tracer.rows[:kept]
        curve = tracer.curve()
        k[:kept] = np.where(curve.k_nl_valid, curve.k_nl, np.nan)
        u[:kept] = curve.displacements
    return k, u, time.perf_counter() - t0, float(forces[kept - 1]) if kept else 0.0


@dataclass(frozen=True)
class RealisationRule:
    """When to stop adding realisations at a force (the adaptive reference).

    The spread of k_nl between realisations is large at small forces (15-21 % of ln k_nl for
    F <= 10 at R = 12) and small where forces are expensive (<= 1.3 % for F >= 1e3), so each
    force gets realisations until the standard error of ln(geometric mean) -- the log spread
    over sqrt(count) -- is at most ``target_sem``, with at least ``min_realisations`` and at
    most the number of seeds given. A realisation runs the forces in order (continuation) up
    to the last force still open plus ``overlap`` more, whose k_nl it discards: they only
    support the log-log spline whose derivative is k_nl, so a truncated curve's values equal a
    full curve's up to the spline's end effect (measured in docs/nsim3d.md).
    """

    target_sem: float = 0.01
    min_realisations: int = 3
    overlap: int = 3

    def __post_init__(self):
        if not (math.isfinite(self.target_sem) and self.target_sem > 0):
            raise DomainError(f"target_sem must be a positive number, got {self.target_sem!r}")
        if not (int(self.min_realisations) == self.min_realisations and self.min_realisations >= 2):
            raise DomainError(f"min_realisations must be an integer >= 2, got {self.min_realisations!r}")
        if not (int(self.overlap) == self.overlap and self.overlap >= 0):
            raise DomainError(f"overlap must be an integer >= 0, got {self.overlap!r}")

    def to_dict(self, max_realisations: int) -> dict:
        return {"target_sem": self.target_sem, "min_realisations": int(self.min_realisations),
                "overlap": int(self.overlap), "max_realisations": int(max_realisations)}

    def stop_reasons(self, k_each: np.ndarray, attempts: np.ndarray, max_realisations: int) -> list[str | None]:
        """Per force: None while it needs another realisation, else why it stops ("target",
        "max", "unreached"). ``k_each`` (realisations, forces), NaN where a realisation did not
        reach or did not run a force; ``attempts`` per force, how many realisations ran it."""
        out: list[str | None] = []
        for j in range(k_each.shape[1]):
            v = k_each[:, j]
            logk = np.log(v[np.isfinite(v) & (v > 0)])
            if attempts[j] < min(self.min_realisations, max_realisations):
                out.append(None)
            elif len(logk) < 2:
                out.append("unreached")
            elif np.std(logk, ddof=1) / math.sqrt(len(logk)) <= self.target_sem:
                out.append("target")
            else:
                out.append("max" if attempts[j] >= max_realisations else None)
        return out


def reference_params(law: str, radius: float, fiber_length: int | None, forces=None, rtol: float = 1e-8,
                     rule: RealisationRule | None = None, n_seeds: int = 0, boundary: str = "clamped") -> dict:
    """What a reference curve was computed with (its ``params``): the law, the sphere, the curve's
    tolerance and forces, the realisation rule if any, and the shell's boundary when it is not
    clamped. A reference read back from a cache reports the same, so a run's result does not
    depend on whether its reference was cached."""
    fs = DEFAULT_FORCES if forces is None else np.asarray(forces, dtype=float)
    params = {"law": law, "radius": float(radius), "fiber_length": fiber_length, "rtol": rtol, "forces": fs.tolist()}
    if boundary != "clamped":
        params["boundary"] = boundary
    if rule is not None:
        params["rule"] = rule.to_dict(n_seeds)
    return params


def reference_curve(law: Law | str, radius: float, fiber_length: int | None, seeds: Sequence[int], *,
                    forces=None, rtol: float = 1e-8, executor=None, rule: RealisationRule | None = None,
                    batch: int = 1, boundary: str = "clamped", **law_params: float) -> Reference3D:
    """SI §2's remote reference over the realisations ``seeds`` (an ``executor``'s ``map``
    spreads them, e.g. a process pool; default serial).

    ``rule=None``: every seed runs every force (the paper's fixed count). With a
    :class:`RealisationRule` the seeds are taken in order -- the rule's minimum first (rounded up
    to whole batches), then ``batch`` at a time (give the executor's worker count, so that a
    batch keeps every worker busy; counts per force can then differ by up to ``batch`` - 1 from a
    serial run's) -- each running the forces up to the
    last one the rule keeps open (plus its support forces);
    ``len(seeds)`` is the maximum per force. The result's ``n_curves``, ``log_sem`` and
    ``stop_reason`` (and :meth:`Reference3D.per_force`) say what each force got. ``boundary``: the
    shell of every realisation (:data:`BOUNDARIES`)."""
    _check_boundary(boundary)
    t0 = time.perf_counter()
    seeds = tuple(int(s) for s in seeds)
    if len(seeds) < 1:
        raise DomainError("give at least one seed for the reference curve")
    if not (int(batch) == batch and batch >= 1):
        raise DomainError(f"batch must be an integer >= 1, got {batch!r}")
    law = as_law(law, **law_params)
    fs = DEFAULT_FORCES if forces is None else np.asarray(forces, dtype=float)
    mapper = map if executor is None else executor.map
    params = reference_params(str(law.f), radius, fiber_length, fs, rtol, rule, len(seeds), boundary)
    m = len(fs)
    if rule is None:
        rows = []
        for row in mapper(_reference_job, [(law, radius, fiber_length, s, fs, rtol, boundary) for s in seeds]):
            rows.append(row)
            _log_realisation(radius, row, len(rows), len(seeds), m)
        used, reasons, runs = seeds, ("fixed",) * m, [m] * len(rows)
    else:
        rows, runs, used = [], [], []
        attempts = np.zeros(m, dtype=int)
        open_ = [None] * m
        while len(used) < len(seeds):
            last = max(j for j in range(m) if open_[j] is None)
            stop = max(min(m, last + 1 + int(rule.overlap)), min(m, 4))     # the spline needs 4 points
            # the minimum at once, rounded up to whole batches (no worker idles through a full curve)
            size = int(batch) if used else -(-int(rule.min_realisations) // int(batch)) * int(batch)
            chunk = seeds[len(used):len(used) + size]
            for row in mapper(_reference_job, [(law, radius, fiber_length, s, fs[:stop], rtol, boundary)
                                             for s in chunk]):
                # beyond the last open force: spline support only
                row["k_nl"] = np.concatenate([row["k_nl"][:last + 1], np.full(m - last - 1, np.nan)])
                row["displacements"] = np.concatenate([row["displacements"], np.full(m - stop, np.nan)])
                rows.append(row)
                runs.append(stop)
                _log_realisation(radius, row, len(rows), len(seeds), stop)
            used = seeds[:len(rows)]
            attempts[:last + 1] += len(chunk)
            open_ = rule.stop_reasons(np.array([r["k_nl"] for r in rows]), attempts, len(seeds))
            if all(r is not None for r in open_):
                break
        reasons = tuple("max" if r is None else r for r in open_)
    k_each = np.array([r["k_nl"] for r in rows])
    d_each = np.array([r["displacements"] for r in rows])
    k0e = np.array([r["k0"] for r in rows])
    failed = [{"seed": r["seed"], "error": r["error"]} for r in rows if "error" in r]
    if failed:
        params["failed_realisations"] = failed
    ref = _combine(fs, k_each, d_each, k0e, tuple(used), params, time.perf_counter() - t0)
    return replace(ref, stop_reason=tuple(reasons), forces_run=np.array(runs, dtype=int),
                   cpu_each=np.array([r["cpu_s"] for r in rows], dtype=float))


def _log_realisation(radius, row, done: int, most: int, forces: int) -> None:
    if "error" in row:
        log.warning("reference R = %g: realisation %d of at most %d (seed %d) FAILED after %.0f s CPU: %s",
                    radius, done, most, row["seed"], row["cpu_s"], row["error"])
        return
    reached = int(np.sum(np.isfinite(row["k_nl"][:forces])))
    log.info("reference R = %g: realisation %d of at most %d (seed %d) done, %d of %d forces reached, "
             "%.0f s CPU", radius, done, most, row["seed"], reached, forces, row["cpu_s"])


def _reference_job(job) -> dict:
    """One realisation; one that raises is returned as reaching no force, with the error, so the
    others (hours of work at R = 25.5) are kept and the reference says which seed failed."""
    law, radius, fiber_length, seed, fs, rtol, boundary = job
    c0 = time.process_time()
    try:
        return reference_realisation(law, radius, fiber_length, seed, forces=fs, rtol=rtol, boundary=boundary)
    except (MemoryError, KeyboardInterrupt):
        raise
    except Exception as exc:            # noqa: BLE001 -- recorded with its type, never silent
        nan = np.full(len(fs), np.nan)
        return {"seed": int(seed), "k0": np.nan, "k_nl": nan, "displacements": nan.copy(), "forces": np.asarray(fs),
                "node": -1, "wall_s": np.nan, "cpu_s": time.process_time() - c0,
                "error": f"{type(exc).__name__}: {exc}"}


def _combine(fs, k_each, d_each, k0e, seeds, params, wall_s) -> Reference3D:
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)          # forces no realisation reached
        logk = np.log(np.where(k_each > 0, k_each, np.nan))
        n = np.sum(np.isfinite(logk), axis=0)
        mean = np.nanmean(logk, axis=0)
        spread = np.where(n > 1, np.nanstd(logk, axis=0, ddof=1), 0.0)
    sem = np.where(n > 0, spread / np.sqrt(np.maximum(n, 1)), np.nan)
    ok = n >= 1
    k_nl = np.full(len(fs), np.nan)
    if ok.any():
        k_nl[ok] = np.exp(isotonic_increasing(mean[ok], w=n[ok].astype(float)))
    k0_ok = k0e[np.isfinite(k0e)]                  # a failed realisation has no k0
    k0 = float(np.mean(k0_ok)) if k0_ok.size else float("nan")
    return Reference3D(fs, k_nl, spread, sem, n, k0, _sem(k0_ok), _sd(k0_ok), k_each, d_each,
                       k0e, seeds, params, wall_s)
