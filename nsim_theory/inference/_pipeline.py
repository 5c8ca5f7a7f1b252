"""Files in, results out: the whole NSIM chain on a folder of measurements.

Inputs (units in the column names):

* ``locations.csv``: ``location_id, role, trace_id, r_um`` and optionally
  ``v_stage_um_per_s, beta_um_per_V, k_trap_pN_per_um`` (per row; else the defaults
  passed in) and ``k_lin_pN_per_um, k_lin_err_pN_per_um`` (k_lin measured elsewhere;
  then ``trace_id`` may be blank). ``role`` is ``remote`` (reference, no cell) or
  ``cell`` (needs ``r_um``).
* traces: a folder with ``<trace_id>.csv`` files (``time_s, voltage_V``), or one CSV
  with ``trace_id, time_s, voltage_V``.
* ``macro.csv``: ``strain, stress_Pa`` of a bulk ramp (strain increasing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataError
from ..laws import Law
from ._calibration import Calibration, MacroCurve, calibrate, macro_modulus
from ._io import Column, read_table
from ._reference import ReferenceCurve, combine_remote
from ._stress import DecayFit, MasterCurve, StressMap, fit_decay, infer_stress, master_curve
from ._traces import TraceResult, TraceSetup, fit_trace

__all__ = ["read_locations", "read_traces", "read_macro", "PipelineResult", "run_pipeline"]

TRACE_COLUMNS = [Column("time_s", allow_nan=True, sorted=True), Column("voltage_V", allow_nan=True)]


def read_locations(path: str | Path, *, defaults: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    """Read and check ``locations.csv`` (see the module); returns columns as arrays."""
    cols = [Column("location_id", "str"), Column("role", "str"), Column("trace_id", "str", required=False,
                                                                          blank_ok=True),
            Column("r_um", blank_ok=True, positive=True),
            Column("v_stage_um_per_s", required=False, blank_ok=True, positive=True),
            Column("beta_um_per_V", required=False, blank_ok=True, positive=True),
            Column("k_trap_pN_per_um", required=False, blank_ok=True, positive=True),
            Column("k_lin_pN_per_um", required=False, blank_ok=True, positive=True),
            Column("k_lin_err_pN_per_um", required=False, blank_ok=True, nonnegative=True)]
    tab = read_table(path, cols)
    n = len(tab)
    out: dict[str, np.ndarray] = {}
    for c in cols:
        if c.name in tab:
            out[c.name] = tab[c.name]
        else:
            out[c.name] = np.full(n, "", dtype=object) if c.kind == "str" else np.full(n, np.nan)
    seen: dict[str, int] = {}
    for j in range(n):
        row = j + 1
        lid, role = out["location_id"][j], out["role"][j]
        if lid in seen:
            raise DataError(f"location_id {lid!r} repeats row {seen[lid]}", file=tab.path, column="location_id",
                            row=row)
        seen[lid] = row
        if role not in ("remote", "cell"):
            raise DataError(f"role must be 'remote' or 'cell', got {role!r}", file=tab.path, column="role", row=row)
        if role == "cell" and not math.isfinite(out["r_um"][j]):
            raise DataError("a cell location needs its distance r_um", file=tab.path, column="r_um", row=row)
        has_k = math.isfinite(out["k_lin_pN_per_um"][j])
        if has_k and not math.isfinite(out["k_lin_err_pN_per_um"][j]):
            raise DataError("k_lin_pN_per_um given without k_lin_err_pN_per_um", file=tab.path,
                            column="k_lin_err_pN_per_um", row=row)
        if not has_k:
            if not out["trace_id"][j]:
                raise DataError("needs a trace_id (or k_lin_pN_per_um with its error)", file=tab.path,
                                column="trace_id", row=row)
            for name in ("v_stage_um_per_s", "beta_um_per_V", "k_trap_pN_per_um"):
                if not math.isfinite(out[name][j]):
                    if defaults and name in defaults:
                        out[name][j] = defaults[name]
                    else:
                        raise DataError(f"no {name} for this trace (add the column or pass a default)",
                                        file=tab.path, column=name, row=row)
    out["_file"] = np.array([tab.path] * n, dtype=object)
    out["_given"] = np.array([c.name for c in cols if c.name in tab], dtype=object)
    return out


def read_traces(path: str | Path, trace_ids: list[str] | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Traces from a folder of ``<trace_id>.csv`` or one long CSV with ``trace_id``.

    From a folder only the named ``trace_ids`` are read (missing ones are left out:
    they get the status ``missing``). A file that is not a usable trace raises DataError.
    """
    p = Path(path)
    if p.is_dir():
        names = trace_ids if trace_ids is not None else sorted(f.stem for f in p.glob("*.csv"))
        out = {}
        for tid in names:
            f = p / f"{tid}.csv"
            if f.is_file():
                tab = read_table(f, TRACE_COLUMNS, min_rows=1)
                out[tid] = (tab["time_s"], tab["voltage_V"])
        return out
    tab = read_table(p, [Column("trace_id", "str"), Column("time_s", allow_nan=True),
                         Column("voltage_V", allow_nan=True)])
    out = {}
    ids = tab["trace_id"]
    for tid in dict.fromkeys(ids):
        rows = np.flatnonzero(ids == tid)
        t = tab["time_s"][rows]
        ok = np.flatnonzero(np.isfinite(t))
        bad = np.flatnonzero(np.diff(t[ok]) <= 0)
        if bad.size:
            j = int(rows[ok[bad[0] + 1]]) + 1
            raise DataError(f"time_s of trace {tid!r} must increase strictly (line {tab.lines[j - 1]}); "
                            "sort the file", file=tab.path, column="time_s", row=j)
        out[str(tid)] = (t, tab["voltage_V"][rows])
    return out


def read_macro(path: str | Path) -> tuple[np.ndarray, np.ndarray, str]:
    """``strain, stress_Pa`` of a bulk strain ramp (strain >= 0, strictly increasing)."""
    tab = read_table(path, [Column("strain", nonnegative=True, sorted=True), Column("stress_Pa")], min_rows=8)
    return tab["strain"], tab["stress_Pa"], tab.path


#: For each trace status, what to check, as (locations.csv column or None, option, what).
_STATUS_HINTS: dict[str, tuple[str | None, str | None, str]] = {
    "missing": ("trace_id", "--traces", "that each trace_id names a file or rows of the traces"),
    "nan": (None, None, "the voltage_V column of the trace files (too many NaN samples)"),
    "too_short": (None, None, "that the trace files hold the pull (too few samples)"),
    "saturated": (None, None, "the detector range: the voltage_V column clips"),
    "non_monotonic": (None, None, "the trace files: the voltage must rise through the pull without a slip "
                      "(sign, offset and rest segments are handled)"),
    "poor_fit": (None, "--model", "the trace model (the spline, the default, follows any smooth pull)"),
    "k_lin_unresolved": ("beta_um_per_V", "--beta", "beta and the stage speed: the bead moves as fast as "
                         "the stage"),
}
_INSTRUMENT = (("beta_um_per_V", "--beta"), ("v_stage_um_per_s", "--stage-speed"))


def failed_traces_message(results: dict[str, TraceResult], remote: list[TraceResult],
                          locations: dict[str, np.ndarray], options: dict) -> str:
    """Why the remote reference cannot be built, in terms of what the user gave."""
    bad = [r for r in remote if not r.success]
    n_all, n_bad_all = len(results), sum(not r.success for r in results.values())
    if not remote:
        return ("no location has role 'remote', so there is no reference curve; the reference needs at "
                "least 2 remote locations (role column)")
    head = (f"every trace failed ({n_bad_all} of {n_all})" if n_bad_all == n_all
            else f"{len(bad)} of {len(remote)} remote traces failed and the reference needs 2 usable ones")
    counts: dict[str, int] = {}
    for r in bad:
        counts[r.status] = counts.get(r.status, 0) + 1
    first = bad[0]
    column, option, what = _STATUS_HINTS.get(first.status, (None, None, "the trace files"))
    given = set(locations.get("_given", ()))
    if first.status == "k_lin_unresolved":
        # name each constant where the user gave it: a column of the locations file, or an option
        where = [f"the {c} column" if c in given else o for c, o in _INSTRUMENT]
        what = f"{what} ({' and '.join(where)})"
    elif column == "trace_id":
        what = f"{what} (the trace_id column of the locations file, and {option})"
    elif option == "--model":
        what = f"{what} (--model; now {options.get('model', 'spline')!r})"
    return (f"{head}: {', '.join(f'{v} {k}' for k, v in counts.items())}; the first, {first.trace_id!r}: "
            f"{first.status}: {first.message}; check {what}")


@dataclass(frozen=True)
class PipelineResult:
    """Every stage of one NSIM analysis."""

    success: bool
    status: str
    message: str
    traces: dict[str, TraceResult] = field(repr=False)
    locations: dict[str, np.ndarray] = field(repr=False)
    reference: ReferenceCurve = field(repr=False)
    macro: MacroCurve | None = field(repr=False)
    calibration: Calibration = field(repr=False)
    stress: StressMap = field(repr=False)
    decay: DecayFit = field(repr=False)
    master: MasterCurve = field(repr=False)


def run_pipeline(locations: dict[str, np.ndarray], traces: dict[str, tuple[np.ndarray, np.ndarray]],
                 macro: tuple[np.ndarray, np.ndarray, str] | None = None, *,
                 calibration: Calibration | None = None, confidence: float = 0.95, n_boot: int = 4000,
                 calibration_boot: int = 200, seed: int = 0,
                 trace_options: dict | None = None, law: Law | str | None = None) -> PipelineResult:
    """Traces -> curves -> remote reference -> a -> stress map -> decay and master curve.

    Give ``macro`` (strain, stress_Pa, file name) to calibrate a, or ``calibration``
    (e.g. ``Calibration.given(2.0, 0.5)``) to use a known factor, not both. ``n_boot``
    replicates bootstrap the decay fit, ``calibration_boot`` the calibration of a (and the error
    of the data's a(R) behind each point's method error); ``seed`` seeds both. ``law``: a law
    whose exact a(R) is reported beside the data's (:func:`~nsim_theory.inference.method_error`).
    """
    if macro is not None and calibration is not None:
        raise DataError("pass a bulk strain ramp (macro) or a known factor a (calibration), not both")
    if macro is None and calibration is None:
        raise DataError("pass a bulk strain ramp (macro) or a known factor a (calibration)")
    opts = trace_options or {}
    results: dict[str, TraceResult] = {}
    n = len(locations["location_id"])
    for j in range(n):
        tid = str(locations["trace_id"][j])
        if not tid or tid in results:
            continue
        if tid not in traces:
            results[tid] = TraceResult(tid, False, "missing", f"no trace file or rows for {tid!r}")
            continue
        setup = TraceSetup(float(locations["v_stage_um_per_s"][j]), float(locations["beta_um_per_V"][j]),
                           float(locations["k_trap_pN_per_um"][j]))
        t, v = traces[tid]
        results[tid] = fit_trace(t, v, setup, trace_id=tid, **opts)
    role = locations["role"]
    remote = [results[str(locations["trace_id"][j])] for j in range(n)
              if role[j] == "remote" and str(locations["trace_id"][j]) in results]
    if sum(r.success for r in remote) < 2:
        raise DataError(failed_traces_message(results, remote, locations, opts),
                        file=str(locations["_file"][0]) if "_file" in locations and n else None)
    reference = combine_remote(remote)
    mac = None
    if calibration is None:
        mac = macro_modulus(macro[0], macro[1], file=macro[2])
        calibration = calibrate(reference, mac, n_boot=calibration_boot, rng=seed)
        if not calibration.success:
            raise DataError(f"calibration failed ({calibration.status}): {calibration.message}; pass a "
                            "known factor (--a) instead", file=macro[2])
    cells = np.flatnonzero(role == "cell")
    k = np.full(cells.size, np.nan)
    dk = np.full(cells.size, np.nan)
    kw = [np.empty((0, 3))] * cells.size   # k_lin per window (none when supplied in the file)
    for i, j in enumerate(cells):
        if math.isfinite(locations["k_lin_pN_per_um"][j]):
            k[i], dk[i] = locations["k_lin_pN_per_um"][j], locations["k_lin_err_pN_per_um"][j]
        else:
            tr = results.get(str(locations["trace_id"][j]))
            if tr is not None and tr.success:
                k[i], dk[i] = tr.k_lin_pN_per_um, tr.k_lin_err_pN_per_um
                kw[i] = tr.k_lin_windows
    stress = infer_stress(locations["r_um"][cells], k, dk, reference, calibration, confidence=confidence,
                          location_id=list(locations["location_id"][cells]), k_lin_windows=kw, law=law)
    ok = stress.applies
    if ok.sum() >= 3:
        # every applicable point has 0 < low < high (infer_stress flags the others); the error of
        # ln sigma that differs from point to point is that of F_eff (the error of a is common to all
        # points and leaves p alone), its log width over 2 z
        z = 2 * float(np.sqrt(2)) * float(__import__("scipy").special.erfinv(confidence))
        lerr = np.log(stress.F_eff_high_pN[ok] / stress.F_eff_low_pN[ok]) / z
        decay = fit_decay(stress.r_um[ok], stress.stress_Pa[ok], log_err=lerr, n_boot=n_boot,
                          confidence=confidence, rng=seed)
    else:
        decay = DecayFit(False, "too_few_points", f"{int(ok.sum())} locations carry a stress; need 3")
    curves = []
    for i, j in enumerate(cells):
        tr = results.get(str(locations["trace_id"][j]))
        if tr is not None and tr.success and ok[i]:
            curves.append((str(locations["location_id"][j]), tr.force_pN, tr.k_nl_pN_per_um, stress.F_eff_pN[i]))
    master = master_curve(reference, curves)
    n_bad = sum(not r.success for r in results.values())
    msg = (f"{len(results) - n_bad} of {len(results)} traces usable; {stress.message}; "
           f"{calibration.message}; decay: {decay.message}")
    return PipelineResult(stress.success, stress.status, msg, results, locations, reference, mac,
                          calibration, stress, decay, master)
