"""NSIM checked in 3D: infer the local stress from simulated probes as an experimentalist
would, and compare it with the stress the simulation knows (SI §2-3, Fig. 3).

The pieces, each usable alone:

* :func:`reference_curve` -- the "remote" k_nl(F) of SI §2: an unstressed network, the probe
  at the node nearest the centre, 22 forces from 1e-2 to 1e5, k_nl by a log-log spline,
  averaged over realisations as a geometric mean with its spread; k0 by linear response.
* :func:`macro_rheology` -- the calibration box of SI §3.4: a periodic network strained
  (isotropic dilation, uniaxial, volume-conserving uniaxial), relaxed at every strain, stress
  by the mean stress theorem; :meth:`MacroRheology.to_macro_curve` gives K(σ).
* :func:`calibrate_3d` -- the factor a of Eq. 1 by :func:`nsim_theory.inference.calibrate`
  (the very function used on measured data) for the experimentalist's reference and for
  the spring law's own two-spring k_nl(F) (the theory's route).
* :func:`infer_probes` -- σ_NSIM = a F_eff(k_lin) at each probe by both routes
  (:func:`nsim_theory.inference.infer_stress`; the theory's F_eff from
  :func:`nsim_theory.numeric.evaluate`), with the per-probe flags.
* :func:`nsim_metrics` -- the numbers the paper reports: log-log regression of σ_NSIM on
  σ_true, Pearson log-log correlations, the fraction within a factor 2, the binned stress
  decay fitted as a pure power and as power plus constant, each with its uncertainty.
* :func:`lame_sphere` -- the exact linear-elastic control: a contracting sphere inside a
  clamped spherical shell, ``u = α r + β / r²``, ``σ_rr = A + B / r³``.
* :func:`max_local_residual` -- equilibrium node by node, relative to the node's own bonds.

Lattice units throughout (spring rest length 1, forces in the units of f).
"""

from __future__ import annotations

import logging
import math
import time
import warnings
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np
from scipy import stats
from scipy.optimize import brentq, least_squares

from nsim_theory import Law, as_law
from nsim_theory.errors import DomainError, NsimError
from nsim_theory.inference import (Calibration, MacroCurve, ReferenceCurve, StressMap, calibrate, infer_stress,
                                   macro_modulus)
from nsim_theory.inference._reference import isotonic_increasing

from . import equilibrium
from .boundaries import axis_frame, deform_box, one_pinned_node
from .energy import SpringEnergy
from .geometry import Network, fcc_box, fcc_sphere
from .probes import force_displacement_curve, linear_stiffness
from .solver import minimize
from .stress import fcc_elastic_constants, macroscopic_stress, project_strain

#: progress of the long computations (reference realisations, macro strain steps) at INFO;
#: ``nsim scene run`` shows it on stderr, a library user turns it on with ``logging``
log = logging.getLogger("lattice.progress")

__all__ = ["Reference3D", "reference_curve", "reference_realisation", "RealisationRule", "theory_reference",
           "MacroRheology", "macro_rheology", "GEOMETRIES", "strain_tensor",
           "calibrate_3d", "NsimProbes", "infer_probes", "theory_feff",
           "Correlation", "log_pearson", "Regression", "log_regression", "Fraction", "within_factor",
           "Decay", "binned_decay", "nsim_metrics",
           "LameSphere", "lame_sphere", "isotropic_moduli", "max_local_residual", "DEFAULT_FORCES"]

#: SI §2: forces from 1e-2 to 1e5 in 22 logarithmic steps
DEFAULT_FORCES = np.logspace(-2, 5, 22)
AXIS_111 = np.ones(3) / math.sqrt(3.0)


# ============================================================================ reference curve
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
        return [{"force": float(f), "realisations": int(n), "geometric_mean": _num(g), "k_nl": _num(k),
                 "log_spread": _num(sp), "log_sem": _num(se), "stop": r}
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
                "forces": self.forces.tolist(), "k_nl": _list(self.k_nl), "log_spread": _list(self.log_spread),
                "n_curves": self.n_curves.tolist(), "log_sem": _list(self.log_sem),
                "stop_reason": list(self.stop_reason) or None, "per_force": self.per_force(),
                "forces_run": None if self.forces_run is None else self.forces_run.tolist(),
                "cpu_each_s": None if self.cpu_each is None else _list(self.cpu_each),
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


def _list(a) -> list:
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, dtype=float)]


def _num(v) -> float | None:
    return float(v) if np.isfinite(v) else None


def reference_realisation(law: Law | str, radius: float, fiber_length: int | None, seed: int, *,
                          forces=None, rtol: float = 1e-8, **law_params: float) -> dict:
    """One realisation of the reference: the probe at the free node nearest the centre, pushed
    along (111) (a central node has no direction towards the centre), ``forces`` applied by
    continuation (:func:`lattice.probes.force_displacement_curve`); k0 by linear response.

    A step that needs a retry is not cross-checked from rest: the curve keeps the quasi-static
    minimum either way, k_nl on the other path differs by <= 1.5e-3 (R = 16, docs/lattice.md)
    against a spread of ~0.15 between realisations, and at R = 25.5 that ramp cost 2.7 times
    the step itself (docs/nsim3d.md, "The reference curve's cost, force by force")."""
    c0 = time.process_time()
    net = fcc_sphere(radius, fiber_length=fiber_length, seed=seed)
    energy = SpringEnergy(net, law, **law_params)
    fixed = net.shell
    r = np.linalg.norm(net.positions, axis=1)
    r = np.where(fixed, np.inf, r)
    node = int(np.argmin(r))
    k0 = float(linear_stiffness(energy, net.positions, fixed, [node], AXIS_111).k[0])
    curve = force_displacement_curve(energy, net.positions, fixed, node, AXIS_111,
                                     forces=DEFAULT_FORCES if forces is None else forces, rtol=rtol,
                                     cross_check=False)
    k = np.where(curve.k_nl_valid, curve.k_nl, np.nan)
    return {"seed": int(seed), "k0": k0, "k_nl": k, "displacements": curve.displacements,
            "forces": curve.forces, "node": node, "wall_s": curve.wall_s, "cpu_s": time.process_time() - c0}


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


def reference_curve(law: Law | str, radius: float, fiber_length: int | None, seeds: Sequence[int], *,
                    forces=None, rtol: float = 1e-8, executor=None, rule: RealisationRule | None = None,
                    batch: int = 1, **law_params: float) -> Reference3D:
    """SI §2's remote reference over the realisations ``seeds`` (an ``executor``'s ``map``
    spreads them, e.g. a process pool; default serial).

    ``rule=None``: every seed runs every force (the paper's fixed count). With a
    :class:`RealisationRule` the seeds are taken in order -- the rule's minimum first (rounded up
    to whole batches), then ``batch`` at a time (give the executor's worker count, so that a
    batch keeps every worker busy; counts per force can then differ by up to ``batch`` - 1 from a
    serial run's) -- each running the forces up to the
    last one the rule keeps open (plus its support forces);
    ``len(seeds)`` is the maximum per force. The result's ``n_curves``, ``log_sem`` and
    ``stop_reason`` (and :meth:`Reference3D.per_force`) say what each force got."""
    t0 = time.perf_counter()
    seeds = tuple(int(s) for s in seeds)
    if len(seeds) < 1:
        raise DomainError("give at least one seed for the reference curve")
    if not (int(batch) == batch and batch >= 1):
        raise DomainError(f"batch must be an integer >= 1, got {batch!r}")
    law = as_law(law, **law_params)
    fs = DEFAULT_FORCES if forces is None else np.asarray(forces, dtype=float)
    mapper = map if executor is None else executor.map
    params = {"law": str(law.f), "radius": float(radius), "fiber_length": fiber_length, "rtol": rtol,
              "forces": fs.tolist()}
    m = len(fs)
    if rule is None:
        rows = []
        for row in mapper(_reference_job, [(law, radius, fiber_length, s, fs, rtol) for s in seeds]):
            rows.append(row)
            _log_realisation(radius, row, len(rows), len(seeds), m)
        used, reasons, runs = seeds, ("fixed",) * m, [m] * len(rows)
    else:
        params["rule"] = rule.to_dict(len(seeds))
        rows, runs, used = [], [], []
        attempts = np.zeros(m, dtype=int)
        open_ = [None] * m
        while len(used) < len(seeds):
            last = max(j for j in range(m) if open_[j] is None)
            stop = max(min(m, last + 1 + int(rule.overlap)), min(m, 4))     # the spline needs 4 points
            # the minimum at once, rounded up to whole batches (no worker idles through a full curve)
            size = int(batch) if used else -(-int(rule.min_realisations) // int(batch)) * int(batch)
            chunk = seeds[len(used):len(used) + size]
            for row in mapper(_reference_job, [(law, radius, fiber_length, s, fs[:stop], rtol) for s in chunk]):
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
    law, radius, fiber_length, seed, fs, rtol = job
    c0 = time.process_time()
    try:
        return reference_realisation(law, radius, fiber_length, seed, forces=fs, rtol=rtol)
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


def theory_reference(law: Law | str, k0: float, *, points: int = 400, k_ratio_max: float = 1e7,
                     **law_params: float) -> ReferenceCurve:
    """The spring law's own two-spring k_nl(F) (SI §4: F = f̃(x), k_nl = f̃'(x), f̃ the odd
    part of f), scaled to the lattice's ``k0``: the reference of the theory's route. Exact at
    every tabulated point (no inversion); tabulated up to k_nl / k0 = ``k_ratio_max``."""
    law = as_law(law, **law_params)
    lo, hi = law.domain
    xmax = min(-lo, hi)
    kt0 = float(law.np.dodd(np.array([0.0]))[0])
    # grow the extension until the stiffening ratio reaches k_ratio_max (or the domain ends)
    top = 1.0 if not math.isfinite(xmax) else 0.999 * xmax
    seen = []                               # the stiffening ratios met on the way: a softening law never exceeds 1
    with np.errstate(all="ignore"):
        for _ in range(200):
            kk = float(np.asarray(law.np.dodd(np.array([top])))[0])
            if math.isfinite(kk) and kk > 0:
                seen.append(kk / kt0)
            if not math.isfinite(kk) or kk / kt0 > k_ratio_max:
                top *= 0.7
            elif kk / kt0 < k_ratio_max / 10 and (not math.isfinite(xmax) or top < 0.99 * xmax):
                top = top * 1.5 if not math.isfinite(xmax) else min(top * 1.5, 0.999 * xmax)
            else:
                break
        x = np.concatenate([[0.0], np.geomspace(top * 1e-6, top, points)])
        F = np.asarray(law.np.odd(x), dtype=float)
        k = np.asarray(law.np.dodd(x), dtype=float) * (k0 / kt0)
    good = np.isfinite(F) & np.isfinite(k) & (k > 0)
    F, k = F[good], k[good]
    ratios = np.concatenate([seen, k / k0]) if len(k) else np.asarray(seen)
    if len(ratios) and ratios.max() <= 1.0 and ratios.min() < 1.0 - 1e-9:
        raise DomainError(f"{law.f} softens (the slope f~' of its odd part falls below f~'(0) and never rises "
                          "above it): NSIM reads stress from stiffening, k_lin > k0, so it has no answer with "
                          "this law")
    keep = np.concatenate([[True], np.diff(F) > 0])
    from nsim_theory.inference import reference_from_arrays
    return reference_from_arrays(F[keep], k[keep], k0_err_pN_per_um=0.0)


def theory_feff(law: Law | str, k_ratio: np.ndarray, **law_params: float) -> tuple[np.ndarray, np.ndarray]:
    """F_eff of the spring law at stiffening ratios ``k_lin / k0`` (the theory's route).

    The ratio maps to the 1D spring's k_lin = ratio · f'(0), that to the 1D tension
    σ₁ = f(f'⁻¹(k_lin)) (bracketed root), and F_eff(σ₁) = f̃((f̃')⁻¹(f'(f⁻¹(σ₁)))) comes from
    :func:`nsim_theory.numeric.evaluate`. Returns ``(F_eff, status)`` with NaN and a nonzero
    :data:`nsim_theory.numeric.STATUS_MESSAGES` code where it does not exist (ratio <= 1:
    ``SOFTENED``)."""
    from nsim_theory.numeric import OK, SOFTENED, NOT_CONVERGED, evaluate
    law = as_law(law, **law_params)
    ratio = np.atleast_1d(np.asarray(k_ratio, dtype=float))
    f0 = float(law.k0)
    sig1 = np.full(ratio.shape, np.nan)
    status = np.full(ratio.shape, OK, dtype=np.int8)
    lo, hi = law.domain
    for i, q in enumerate(ratio):
        if not (math.isfinite(q) and q > 1.0):
            status[i] = SOFTENED
            continue
        target = q * f0
        g = lambda x: float(law.np.df(np.array([x]))[0]) - target  # noqa: E731
        b = 1.0 if not math.isfinite(hi) else 0.5 * hi
        with np.errstate(all="ignore"):
            for _ in range(200):
                gb = g(b)
                if math.isfinite(gb) and gb > 0:
                    break
                b = b * 2 if not math.isfinite(hi) else 0.5 * (b + hi)
            try:
                x = brentq(g, 0.0, b, xtol=1e-300, rtol=1e-15, maxiter=400)
                sig1[i] = float(law.np.f(np.array([x]))[0])
            except (ValueError, RuntimeError):
                status[i] = NOT_CONVERGED
    ok = status == OK
    feff = np.full(ratio.shape, np.nan)
    if ok.any():
        res = evaluate(law, sig1[ok], errors="flag")
        feff[ok] = np.where(res.usable, res.feff, np.nan)
        st = status[ok]
        st[~res.usable] = res.status[~res.usable]
        status[ok] = st
    return feff, status


# ============================================================================ macro rheology
#: SI §3.4 strain geometries (unit strain tensors; the uniaxial ones along (111), like the probes)
GEOMETRIES = ("isotropic", "uniaxial", "volume-conserving")


def strain_tensor(geometry: str, gamma: float = 1.0, axis=(1.0, 1.0, 1.0)) -> np.ndarray:
    """The strain matrix γ ê_γ of SI §3.4 for ``geometry``."""
    q = axis_frame(axis)
    if geometry == "isotropic":
        d = np.eye(3)
    elif geometry == "uniaxial":
        d = q @ np.diag([1.0, 0.0, 0.0]) @ q.T
    elif geometry == "volume-conserving":
        d = q @ np.diag([1.0, -0.5, -0.5]) @ q.T
    else:
        raise DomainError(f"geometry must be one of {', '.join(GEOMETRIES)}, got {geometry!r}")
    return gamma * d


@dataclass(frozen=True, repr=False)
class MacroRheology:
    """A periodic box strained step by step: scalar stress σ = Tr(γ̂·σ̂)/‖γ̂‖ (SI §3.4) at
    each strain reached, the full tensors, and the solver outcome per step."""

    geometry: str
    strains: np.ndarray
    stress: np.ndarray               # scalar stress per strain (NaN where not converged)
    stress_tensors: np.ndarray       # (n, 3, 3)
    converged: np.ndarray
    max_relative_residual: float
    max_local_residual: float
    nodes: int
    bonds: int
    params: dict
    wall_s: float
    failures: tuple[str, ...] = ()   # "gamma = G: the minimiser's message" per step not relaxed

    @property
    def success(self) -> bool:
        return bool(self.converged.all())

    @property
    def message(self) -> str:
        text = (f"{self.geometry}: {int(self.converged.sum())} of {len(self.strains)} strains relaxed "
                f"({self.nodes} nodes)")
        return text + "".join(f"; not relaxed at {f}" for f in self.failures)

    def to_macro_curve(self) -> MacroCurve:
        """K = dσ/dγ by the log-log smoothing spline of :func:`nsim_theory.inference.macro_modulus`."""
        ok = self.converged & (self.stress > 0)
        return macro_modulus(self.strains[ok], self.stress[ok])

    def to_dict(self) -> dict:
        out = {"geometry": self.geometry, "success": self.success, "message": self.message,
               "nodes": self.nodes, "bonds": self.bonds, "max_relative_residual": self.max_relative_residual,
               "max_local_residual": self.max_local_residual, "params": dict(self.params),
               "strains": self.strains.tolist(), "stress": _list(self.stress), "wall_s": round(self.wall_s, 3),
               "failures": list(self.failures)}
        try:
            m = self.to_macro_curve()
            out.update({"K0": m.K0_Pa, "K0_err": m.K0_err_Pa, "K": _list(m.K_Pa)})
        except NsimError as exc:
            out["K_error"] = str(exc)
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        return {"strains": self.strains, "stress": self.stress, "stress_tensors": self.stress_tensors,
                "converged": self.converged}

    @classmethod
    def from_arrays(cls, arrays, summary: dict) -> "MacroRheology":
        return cls(summary["geometry"], np.asarray(arrays["strains"]), np.asarray(arrays["stress"]),
                   np.asarray(arrays["stress_tensors"]), np.asarray(arrays["converged"], dtype=bool),
                   summary["max_relative_residual"], summary["max_local_residual"], summary["nodes"],
                   summary["bonds"], summary["params"], summary["wall_s"], tuple(summary.get("failures", ())))

    def __repr__(self) -> str:
        return f"MacroRheology({self.message})"


def macro_rheology(law: Law | str, n: int, geometry: str = "isotropic", *, strains=None,
                   fiber_length: int | None = 10, seed: int = 0, rtol: float = 1e-8,
                   network: Network | None = None, **law_params: float) -> MacroRheology:
    """SI §3.4: an ``n``³-cell periodic box under ``geometry`` strain (default γ from 1e-5 to
    0.46 in 30 log steps), the box deformed Lees-Edwards style (:func:`deform_box`), relaxed
    at every step from the previous equilibrium mapped affinely, stress by the mean stress
    theorem (:func:`lattice.stress.macroscopic_stress`, Cauchy, current volume). One node is
    pinned (translations). A step that fails to converge is recorded and the ramp goes on."""
    t0 = time.perf_counter()
    law = as_law(law, **law_params)
    g = np.geomspace(1e-5, 0.46, 30) if strains is None else np.asarray(strains, dtype=float)
    if g.ndim != 1 or len(g) < 2 or not np.all(np.diff(g) > 0) or not g[0] > 0:
        raise DomainError("strains must be increasing positive values")
    unit = strain_tensor(geometry)
    net = network if network is not None else fcc_box(n, fiber_length=fiber_length, seed=seed)
    fixed = one_pinned_node(net)
    sig = np.full(len(g), np.nan)
    tens = np.full((len(g), 3, 3), np.nan)
    conv = np.zeros(len(g), dtype=bool)
    x_prev, f_prev = np.array(net.positions), np.eye(3)
    worst_rel, worst_loc, failures = 0.0, 0.0, []
    prec = None         # one AMG hierarchy up the strains, refreshed when CG slows (24^3: 66 s CPU, was 103)
    for i, gamma in enumerate(g):
        f = np.eye(3) + gamma * unit
        energy = SpringEnergy(net, law, box=deform_box(net, f))
        x0 = (x_prev @ np.linalg.inv(f_prev).T) @ f.T
        res = minimize(energy, x0, fixed, rtol=rtol, preconditioner=prec, amg_refresh="on-growth")
        prec = res.preconditioner if res.success else None
        log.info("macro box %d^3 %s: strain %d of %d (gamma = %.3g) %s, %.0f s", n, geometry, i + 1, len(g),
                 gamma, "relaxed" if res.success else "NOT relaxed", time.perf_counter() - t0)
        if not res.success:
            failures.append(f"gamma = {gamma:.3g}: {res.message}")
            continue
        conv[i] = True
        x_prev, f_prev = np.array(res.positions), f
        tens[i] = macroscopic_stress(energy, res.positions)
        sig[i] = project_strain(tens[i], unit)
        worst_rel = max(worst_rel, res.relative_residual)
        worst_loc = max(worst_loc, max_local_residual(energy, res.positions, fixed))
    params = {"law": str(law.f), "n": int(n), "fiber_length": fiber_length, "seed": int(seed), "rtol": rtol,
              "geometry": geometry}
    return MacroRheology(geometry, g, sig, tens, conv, worst_rel, worst_loc, net.n_nodes, net.n_bonds, params,
                         time.perf_counter() - t0, tuple(failures))


def calibrate_3d(reference: Reference3D | ReferenceCurve, macro: MacroRheology | MacroCurve,
                 **options) -> Calibration:
    """The factor a of Eq. 1 (σ = a F_eff) by :func:`nsim_theory.inference.calibrate`:
    the same code as for measured data (units: lattice stress per lattice force)."""
    ref = reference.to_reference() if isinstance(reference, Reference3D) else reference
    mac = macro.to_macro_curve() if isinstance(macro, MacroRheology) else macro
    return calibrate(ref, mac, **options)


# ============================================================================ NSIM at the probes
@dataclass(frozen=True, repr=False)
class NsimProbes:
    """NSIM at every probe by the experimentalist's route (reference curve) and the theory's
    (the spring law's exact F_eff), beside the true local stress projected on the probe
    direction. ``flag`` is :data:`nsim_theory.inference.FLAGS`; ``outside`` marks k_lin <= k0."""

    r: np.ndarray
    k_lin: np.ndarray
    sigma_true: np.ndarray
    sigma_nsim: np.ndarray
    sigma_low: np.ndarray
    sigma_high: np.ndarray
    feff: np.ndarray
    flag: np.ndarray
    sigma_theory: np.ndarray
    feff_theory: np.ndarray
    k0: float
    calibration: Calibration
    theory_calibration: Calibration | None

    @property
    def outside(self) -> np.ndarray:
        """Probes with a k_lin at or below k0 (compressed or buckled: NSIM has no answer)."""
        return np.isfinite(self.k_lin) & (self.k_lin <= self.k0)

    def flag_counts(self) -> dict[str, int]:
        vals, counts = np.unique(self.flag.astype(str), return_counts=True)
        return {str(v): int(c) for v, c in zip(vals, counts)}

    def arrays(self) -> dict[str, np.ndarray]:
        return {"r": self.r, "k_lin": self.k_lin, "sigma_true": self.sigma_true, "sigma_nsim": self.sigma_nsim,
                "sigma_low": self.sigma_low, "sigma_high": self.sigma_high, "feff": self.feff,
                "flag": self.flag.astype(str), "sigma_theory": self.sigma_theory, "feff_theory": self.feff_theory}


def infer_probes(r: np.ndarray, k_lin: np.ndarray, sigma_true: np.ndarray, reference: Reference3D,
                 calibration: Calibration, *, law: Law | str | None = None,
                 theory_calibration: Calibration | None = None, confidence: float = 0.95) -> NsimProbes:
    """NSIM at simulated probes. k_lin from linear response carries no measurement error
    (0 is passed); the reference's k0 error and the calibration's error still enter the
    intervals. The theory's route needs ``law`` and ``theory_calibration`` (else NaN)."""
    r = np.asarray(r, dtype=float)
    k = np.asarray(k_lin, dtype=float)
    s = np.asarray(sigma_true, dtype=float)
    ref = reference.to_reference()
    smap: StressMap = infer_stress(r, k, np.zeros_like(k), ref, calibration, confidence=confidence,
                                   reference_systematic=0.0)
    st = np.full(len(k), np.nan)
    ft = np.full(len(k), np.nan)
    if law is not None and theory_calibration is not None and theory_calibration.success:
        ft, _ = theory_feff(law, k / reference.k0)
        st = theory_calibration.a_Pa_per_pN * ft
    return NsimProbes(r, k, s, smap.stress_Pa, smap.stress_low_Pa, smap.stress_high_Pa, smap.F_eff_pN,
                      smap.flag.astype(str), st, ft, reference.k0, calibration, theory_calibration)


# ============================================================================ metrics
@dataclass(frozen=True)
class Correlation:
    """Pearson correlation of ln a with ln b, with a Fisher-z interval."""

    rho: float
    ci: tuple[float, float]
    n: int

    def to_dict(self) -> dict:
        return {"rho": self.rho, "ci": list(self.ci), "n": self.n}


def log_pearson(a, b, confidence: float = 0.95) -> Correlation:
    """Pearson ρ(ln a, ln b) over the points where both are positive and finite."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
    n = int(ok.sum())
    if n < 4:
        return Correlation(math.nan, (math.nan, math.nan), n)
    rho = float(stats.pearsonr(np.log(a[ok]), np.log(b[ok])).statistic)
    z = math.atanh(max(min(rho, 1 - 1e-15), -1 + 1e-15))
    h = stats.norm.ppf(0.5 + confidence / 2) / math.sqrt(n - 3)
    return Correlation(rho, (math.tanh(z - h), math.tanh(z + h)), n)


@dataclass(frozen=True)
class Regression:
    """ln y = ln prefactor + exponent · ln x (least squares), with standard errors."""

    exponent: float
    exponent_err: float
    prefactor: float
    prefactor_log_err: float
    n: int

    def to_dict(self) -> dict:
        return {"exponent": self.exponent, "exponent_err": self.exponent_err, "prefactor": self.prefactor,
                "prefactor_log_err": self.prefactor_log_err, "n": self.n}


def log_regression(x, y) -> Regression:
    """The paper's "log-log linear regression" of y on x (positive, finite points)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    n = int(ok.sum())
    if n < 3 or np.ptp(np.log(x[ok])) == 0:
        return Regression(math.nan, math.nan, math.nan, math.nan, n)
    res = stats.linregress(np.log(x[ok]), np.log(y[ok]))
    return Regression(float(res.slope), float(res.stderr), float(math.exp(res.intercept)),
                      float(res.intercept_stderr), n)


@dataclass(frozen=True)
class Fraction:
    """A fraction k / n with its Wilson score interval."""

    value: float
    ci: tuple[float, float]
    k: int
    n: int

    def to_dict(self) -> dict:
        return {"value": self.value, "ci": list(self.ci), "k": self.k, "n": self.n}


def within_factor(estimate, truth, factor: float = 2.0, confidence: float = 0.95) -> Fraction:
    """Fraction of points with truth/factor <= estimate <= truth·factor (Fig. 3e)."""
    e, t = np.asarray(estimate, dtype=float), np.asarray(truth, dtype=float)
    ok = np.isfinite(e) & np.isfinite(t) & (t > 0) & (e > 0)
    n = int(ok.sum())
    if n == 0:
        return Fraction(math.nan, (math.nan, math.nan), 0, 0)
    q = e[ok] / t[ok]
    k = int(np.sum((q >= 1 / factor) & (q <= factor)))
    z = stats.norm.ppf(0.5 + confidence / 2)
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return Fraction(p, (max(0.0, c - h), min(1.0, c + h)), k, n)


@dataclass(frozen=True, repr=False)
class Decay:
    """Binned stress decay: bins in log r, the mean stress per bin, fitted as σ = A r^-p
    (pure power, log-log least squares over bins) and σ = A r^-p + C (power plus constant,
    least squares in log σ); intervals by resampling the probes and re-binning."""

    p: float
    p_ci: tuple[float, float]
    prefactor: float
    p_pc: float                      # power + constant
    p_pc_ci: tuple[float, float]
    constant_pc: float
    r_bins: np.ndarray
    mean: np.ndarray
    sem: np.ndarray
    count: np.ndarray
    n_boot: int

    def to_dict(self) -> dict:
        return {"p": self.p, "p_ci": list(self.p_ci), "prefactor": self.prefactor, "p_power_plus_constant": self.p_pc,
                "p_power_plus_constant_ci": list(self.p_pc_ci), "constant": self.constant_pc,
                "r_bins": _list(self.r_bins), "mean": _list(self.mean), "sem": _list(self.sem),
                "count": self.count.tolist(), "n_boot": self.n_boot}


def _bin_means(r, s, edges):
    idx = np.digitize(r, edges) - 1
    nb = len(edges) - 1
    ok = (idx >= 0) & (idx < nb)
    cnt = np.bincount(idx[ok], minlength=nb)
    tot = np.bincount(idx[ok], weights=s[ok], minlength=nb)
    sq = np.bincount(idx[ok], weights=s[ok] ** 2, minlength=nb)
    rr = np.bincount(idx[ok], weights=np.log(r[ok]), minlength=nb)
    with np.errstate(all="ignore"):
        mean = tot / cnt
        var = np.maximum(sq / cnt - mean ** 2, 0.0) * cnt / np.maximum(cnt - 1, 1)
        rc = np.exp(rr / cnt)
    return rc, mean, np.sqrt(var / np.maximum(cnt, 1)), cnt


def _fit_power(rc, m) -> tuple[float, float]:
    ok = np.isfinite(m) & (m > 0)
    if ok.sum() < 3:
        return math.nan, math.nan
    res = stats.linregress(np.log(rc[ok]), np.log(m[ok]))
    return -float(res.slope), float(math.exp(res.intercept))


def _fit_power_constant(rc, m, p0: float) -> tuple[float, float]:
    ok = np.isfinite(m) & (m > 0)
    if ok.sum() < 4:
        return math.nan, math.nan
    x, y = rc[ok], m[ok]
    x0 = float(np.exp(np.mean(np.log(x))))

    def resid(th):
        la, p, c = th
        return np.log(np.exp(la) * (x / x0) ** (-p) + np.exp(c) * y.min()) - np.log(y)

    best = None
    for c_start in (-6.0, -2.0, 0.0):
        start = [float(np.log(np.interp(x0, x, y))), float(np.clip(p0, -1.9, 11.9)) if math.isfinite(p0) else 2.0,
                 c_start]
        sol = least_squares(resid, start, bounds=([-np.inf, -2.0, -40.0], [np.inf, 12.0, 5.0]))
        if best is None or sol.cost < best.cost:
            best = sol
    return float(best.x[1]), float(np.exp(best.x[2]) * y.min())


def binned_decay(r, sigma, *, bins: int | np.ndarray = 8, r_range: tuple[float, float] | None = None,
                 n_boot: int = 400, confidence: float = 0.95,
                 rng: np.random.Generator | int | None = 0) -> Decay:
    """Fig. 3f / SI Fig. 7e: mean σ in ``bins`` logarithmic bins of r, fitted as a pure power
    and as power plus constant; ``n_boot`` resamplings of the points give the intervals."""
    r, s = np.asarray(r, dtype=float), np.asarray(sigma, dtype=float)
    ok = np.isfinite(r) & np.isfinite(s) & (r > 0)
    r, s = r[ok], s[ok]
    if len(r) < 6:
        nan2 = (math.nan, math.nan)
        return Decay(math.nan, nan2, math.nan, math.nan, nan2, math.nan, np.zeros(0), np.zeros(0), np.zeros(0),
                     np.zeros(0, dtype=int), 0)
    lo, hi = (r.min(), r.max() * (1 + 1e-9)) if r_range is None else r_range
    edges = np.geomspace(lo, hi, bins + 1) if np.ndim(bins) == 0 else np.asarray(bins, dtype=float)
    rc, m, se, cnt = _bin_means(r, s, edges)
    p, a = _fit_power(rc, m)
    p_pc, c_pc = _fit_power_constant(rc, m, p)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    bp, bpc = [], []
    for _ in range(n_boot):
        idx = gen.integers(0, len(r), len(r))
        rcb, mb, _, _ = _bin_means(r[idx], s[idx], edges)
        q, _ = _fit_power(rcb, mb)
        if math.isfinite(q):
            bp.append(q)
        if n_boot and len(bpc) < max(50, n_boot // 4):       # the 3-parameter fit is slower
            q2, _ = _fit_power_constant(rcb, mb, p)
            if math.isfinite(q2):
                bpc.append(q2)
    al = (1 - confidence) / 2
    ci = tuple(float(v) for v in np.quantile(bp, [al, 1 - al])) if len(bp) > 10 else (math.nan, math.nan)
    ci2 = tuple(float(v) for v in np.quantile(bpc, [al, 1 - al])) if len(bpc) > 10 else (math.nan, math.nan)
    return Decay(p, ci, a, p_pc, ci2, c_pc, rc, m, se, cnt, n_boot)


def nsim_metrics(probes: NsimProbes, *, r_eq: np.ndarray | None = None, bins: int = 8, n_boot: int = 400,
                 rng: int = 0, decay: bool = True) -> dict:
    """The paper's numbers for one scene's probes (see the module docstring); ``r_eq``: the
    distances in the equilibrium frame (``probes.r`` is the reference frame); ``decay=False``
    skips the decay fits (a homogeneous field has none)."""
    ok = probes.flag == "ok"
    st, sn = probes.sigma_true, probes.sigma_nsim
    reg = log_regression(st[ok], sn[ok])
    reg_t = log_regression(st, probes.sigma_theory)
    w2 = within_factor(sn[ok], st[ok], 2.0)
    w2t = within_factor(probes.sigma_theory, st, 2.0)
    # SI §3.3 regresses the other way: σ_loc (true) on σ_NSIM
    reg_inv = log_regression(sn[ok], st[ok])
    out = {"regression": reg.to_dict(), "regression_theory": reg_t.to_dict(),
           "regression_true_on_nsim": reg_inv.to_dict(),
           "rho_klin_r": log_pearson(probes.k_lin, probes.r).to_dict(),
           "rho_sigma_r": log_pearson(st, probes.r).to_dict(),
           "rho_klin_sigma": log_pearson(probes.k_lin, st).to_dict(),
           "within_factor_2": w2.to_dict(), "within_factor_2_theory": w2t.to_dict(),
           "outside_nsim": int(probes.outside.sum()), "no_k_lin": int(np.sum(~np.isfinite(probes.k_lin))),
           "flags": probes.flag_counts(),
           "probes": int(len(probes.k_lin)), "negative_true_stress": int(np.sum(st <= 0))}
    if not decay:
        return out
    if np.sum(np.isfinite(probes.r) & (probes.r > 0)) < 6:      # too few probes for a decay
        empty = binned_decay(np.zeros(0), np.zeros(0)).to_dict()
        out.update(decay_true=empty, decay_nsim=empty, decay_true_equilibrium=empty)
        return out
    lo, hi = float(np.nanmin(probes.r)), float(np.nanmax(probes.r)) * (1 + 1e-9)
    edges = np.geomspace(lo, hi, bins + 1)
    out["decay_true"] = binned_decay(probes.r, st, bins=edges, n_boot=n_boot, rng=rng).to_dict()
    nsim_r, nsim_s = probes.r[ok], sn[ok]
    out["decay_nsim"] = binned_decay(nsim_r, nsim_s, bins=edges, n_boot=n_boot, rng=rng).to_dict()
    if r_eq is not None:
        r_eq = np.asarray(r_eq, dtype=float)
        e2 = np.geomspace(float(np.nanmin(r_eq)), float(np.nanmax(r_eq)) * (1 + 1e-9), bins + 1)
        out["decay_true_equilibrium"] = binned_decay(r_eq, st, bins=e2, n_boot=n_boot, rng=rng).to_dict()
    return out


# ============================================================================ Lamé control
@dataclass(frozen=True, repr=False)
class LameSphere:
    """Linear elasticity of a ball of radius ``a`` shrunk by ``c`` (u(a) = −c a) inside an
    isotropic shell clamped at radius ``R``: ``u = α r + β / r²`` with α = c a³/(R³ − a³),
    β = −α R³ (independent of the moduli), ``σ_rr = 3K α − 4G β / r³ = A + B / r³``,
    ``σ_θθ = 3K α + 2G β / r³``."""

    cell_radius: float
    radius: float
    contraction: float
    bulk: float
    shear: float

    @property
    def alpha(self) -> float:
        a, big = self.cell_radius, self.radius
        return self.contraction * a ** 3 / (big ** 3 - a ** 3)

    @property
    def beta(self) -> float:
        return -self.alpha * self.radius ** 3

    @property
    def A(self) -> float:
        return 3.0 * self.bulk * self.alpha

    @property
    def B(self) -> float:
        return -4.0 * self.shear * self.beta

    def displacement(self, r) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        return self.alpha * r + self.beta / r ** 2

    def sigma_rr(self, r) -> np.ndarray:
        return self.A + self.B / np.asarray(r, dtype=float) ** 3

    def sigma_tt(self, r) -> np.ndarray:
        return self.A - 0.5 * self.B / np.asarray(r, dtype=float) ** 3

    def to_dict(self) -> dict:
        return {"cell_radius": self.cell_radius, "radius": self.radius, "contraction": self.contraction,
                "bulk": self.bulk, "shear": self.shear, "A": self.A, "B": self.B, "alpha": self.alpha,
                "beta": self.beta}


def isotropic_moduli(k0: float) -> tuple[float, float]:
    """Bulk and (Voigt-averaged) shear modulus of the undiluted FCC central-spring lattice of
    spring stiffness ``k0``: K = (C11 + 2 C12)/3, G = (C11 − C12 + 3 C44)/5."""
    c = fcc_elastic_constants(k0)
    return (c["C11"] + 2 * c["C12"]) / 3.0, (c["C11"] - c["C12"] + 3 * c["C44"]) / 5.0


def lame_sphere(cell_radius: float, radius: float, contraction: float, *, bulk: float | None = None,
                shear: float | None = None, k0: float | None = None) -> LameSphere:
    """The Lamé control; moduli given, or from ``k0`` by :func:`isotropic_moduli`."""
    if not 0 < cell_radius < radius:
        raise DomainError(f"need 0 < cell_radius < radius, got {cell_radius}, {radius}")
    if bulk is None or shear is None:
        if k0 is None:
            raise DomainError("give bulk and shear, or k0")
        bulk, shear = isotropic_moduli(k0)
    return LameSphere(float(cell_radius), float(radius), float(contraction), float(bulk), float(shear))


# ============================================================================ equilibrium node by node
def max_local_residual(energy: SpringEnergy, x: np.ndarray, fixed: np.ndarray, *,
                       external: np.ndarray | None = None) -> float:
    """Largest, over free nodes, of |net force on the node| / max(largest |tension| among the
    node's own bonds, 1e-6): the one definition of :mod:`lattice.equilibrium`, the number the
    minimiser tests at its defaults."""
    return equilibrium.max_local_residual(energy, x, fixed, external=external)
