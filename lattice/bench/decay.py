"""Stress decay against sphere size: does the true radial stress around a contracted
cell keep decaying as r⁻² for exponential springs while linear springs approach the Lamé r⁻³ as
the clamped shell recedes (R = 25.5, 40, 55)?

One *record* per (radius, law): the pinned sphere relaxed (:func:`lattice.scenes.pinned_sphere`
with no probes), the true radial stress at every free node between the cell and the shell fitted
by :func:`lattice.nsim.binned_decay`, the Lamé solution of the same geometry over the same bins,
the solver's outcome and its cost. Records are JSON-able dicts, stored one file per run
(:func:`save_record`); the table and the figure of ``docs/notes/lattice-runs.md`` are drawn from those files
only (:func:`decay_table`, :func:`decay_figure`, :func:`update_doc`).

Face: ``python -m lattice.bench.decay run --radius 40 --law exponential --out DIR`` and
``python -m lattice.bench.decay render DIR``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

from nsim_theory.atomic import write_atomic
from nsim_theory.jsonable import jsonable
from nsim_theory.errors import DomainError, NsimError

from .._lib.memory import freed_memory_kept, keep_freed_memory, peak_memory_mb
from ..measure import directions_to_center, local_stress, project
from ..network import SpringEnergy, contracted_ball
from ..nsim import binned_decay, lame_sphere, max_local_residual
from ..scenes import pinned_sphere
from .suites import machine_info

__all__ = ["LAWS", "field_decay", "decay_record", "save_record", "load_records", "realisations", "decay_table",
           "decay_figure", "update_doc", "cost_scaling", "benchmark_page"]

#: the two spring laws compared, both with k0 = 50 (so one Lamé solution serves both)
LAWS = {"exponential": "exp(50*x) - 1", "linear": "50*x"}
TABLE_START, TABLE_END = "<!-- decay-vs-radius:start -->", "<!-- decay-vs-radius:end -->"


def field_decay(energy, x: np.ndarray, fixed: np.ndarray, cell_radius: float, radius: float, *,
                contraction: float, inner: float | None = None, margin: float = 5.0, bins: int = 8,
                n_boot: int = 200, rng: int = 0) -> dict:
    """Decay of the true radial stress over every free node with ``inner < r < radius - margin``
    (``inner`` defaults to one bond beyond the cell, ``cell_radius + 1.1``): local stress
    projected on the direction to the centre in the equilibrium configuration ``x``, ``r`` in the
    reference frame, ``bins`` logarithmic bins; the Lamé control (pure power and power + constant)
    over the same bins."""
    r = np.linalg.norm(energy.network.positions, axis=1)
    lo = cell_radius + 1.1 if inner is None else float(inner)
    nodes = np.nonzero(~np.asarray(fixed, bool) & (r > lo) & (r < radius - margin))[0]
    if len(nodes) < 6:
        raise DomainError(f"only {len(nodes)} free nodes between r = {lo:g} and {radius - margin:g}")
    sig = project(local_stress(energy, x)[nodes], directions_to_center(x, nodes))
    edges = np.geomspace(float(r[nodes].min()), float(r[nodes].max()) * (1 + 1e-9), bins + 1)
    d = binned_decay(r[nodes], sig, bins=edges, n_boot=n_boot, rng=rng).to_dict()
    lame = lame_sphere(cell_radius, radius, contraction, k0=energy.law.k0)
    dl = binned_decay(r[nodes], lame.sigma_rr(r[nodes]), bins=edges, n_boot=0).to_dict()
    return {"nodes_used": int(len(nodes)), "r_range": [lo, radius - margin], "edges": edges.tolist(),
            "decay": d, "lame": {"p": dl["p"], "p_power_plus_constant": dl["p_power_plus_constant"],
                                 **lame.to_dict()}}


def _machine() -> str:
    m = machine_info()
    return f"{m['cpu'] or platform.machine()}, {m['cores']} cores, numpy {m['numpy']}, scipy {m['scipy']}, pyamg {m['pyamg']}"


def _cpu_s() -> float:
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


def decay_record(radius: float, law: str = "exponential", *, contraction: float = 0.55,
                 cell_radius: float = 5.1, fiber_length: int = 22, seed: int = 0, margin: float = 5.0,
                 bins: int = 8, n_boot: int = 200, callback=None) -> dict:
    """Relax one pinned sphere (``law``: a key of :data:`LAWS`) and measure its decay: a
    JSON-able record with the parameters, the solver's outcome (success, relative residual,
    max local residual, load path), the decay fits, the Lamé values, wall/CPU time and peak RSS.
    ``callback(load, result)`` after each converged load step (progress of long runs)."""
    if law not in LAWS:
        raise DomainError(f"law must be one of {', '.join(LAWS)}, got {law!r}")
    load0 = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    t0, c0 = time.perf_counter(), _cpu_s()
    sc = pinned_sphere(radius, contraction, cell_radius=cell_radius, fiber_length=fiber_length, seed=seed,
                       probes=0, margin=margin, law=LAWS[law], callback=callback)
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    net = sc.network
    energy = SpringEnergy(net, LAWS[law])
    fixed = contracted_ball(net, cell_radius, contraction).fixed
    x = np.asarray(sc.positions)
    res = sc.solve.result if hasattr(sc.solve, "result") else sc.solve
    rec = {"radius": float(net.radius), "law": law, "law_expression": LAWS[law], "contraction": contraction,
           "cell_radius": cell_radius, "fiber_length": fiber_length, "seed": seed, "margin": margin,
           "nodes": int(net.n_nodes), "free_nodes": int((~fixed).sum()), "bonds": int(len(net.bonds)),
           "success": bool(sc.success), "message": sc.message,
           "relative_residual": float(res.relative_residual), "max_local_residual":
           float(max_local_residual(energy, x, fixed)), "max_bond_force": float(res.max_bond_force),
           "solver": jsonable({**sc.solve.summary(), "step_iterations": list(getattr(sc.solve, "step_iterations", ()))}), "minimize_wall_s": round(wall, 1), "minimize_cpu_s": round(cpu, 1),
           "peak_rss_mb": peak_memory_mb(), "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
           "machine": _machine(),
           "malloc": "heap, freed memory kept" if freed_memory_kept() else "default",
           "load_average_start_end": None if load0 is None else [round(load0, 2), round(os.getloadavg()[0], 2)]}
    if sc.success:
        try:
            rec.update(field_decay(energy, x, fixed, cell_radius, float(net.radius), contraction=contraction,
                                   margin=margin, bins=bins, n_boot=n_boot))
        except DomainError as exc:          # keep the relaxed run's record; say why there is no fit
            rec["decay_error"] = str(exc)
    return rec


def save_record(record: dict, out: str | Path) -> Path:
    """Write ``record`` atomically as ``OUT/R{radius}-{law}.json``."""
    path = Path(out) / f"R{record['radius']:g}-{record['law']}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json.dumps(jsonable(record), indent=1, sort_keys=True) + "\n")
    return path


def load_records(folder: str | Path) -> list[dict]:
    """Every ``R*-*.json`` record in ``folder``, then the records of sweeps stored in its
    subfolders (``nsim scene sweep lattice.bench.decay:decay_record ... --out FOLDER/NAME``: one
    task file per seed, the record under ``result``, tagged with its ``source``); sorted by radius,
    law, seed, the folder's own records first."""
    folder = Path(folder)
    recs = [json.loads(p.read_text()) for p in sorted(folder.glob("R*-*.json"))]
    for path in sorted(folder.glob("*/*.json")):
        try:
            doc = json.loads(path.read_text())
        except ValueError:
            continue
        rec = doc.get("result") if isinstance(doc, dict) and "task" in doc else None
        if isinstance(rec, dict) and {"radius", "law", "seed"} <= rec.keys():
            recs.append({**rec, "source": str(path.relative_to(folder))})
    return sorted(recs, key=lambda d: (d["radius"], d["law"], d.get("seed", 0), "source" in d))


def _by_radius(records: list[dict]) -> dict[float, dict[str, dict]]:
    """radius -> law -> the record shown (the folder's own run before a sweep's, lowest seed first)."""
    out: dict[float, dict[str, dict]] = {}
    for d in records:
        out.setdefault(float(d["radius"]), {}).setdefault(d["law"], d)
    return out


def realisations(records: list[dict]) -> dict[tuple[float, str], dict]:
    """(radius, law) -> the decay exponent over network seeds (one record per seed, the folder's own
    first): ``seeds``, ``p`` per seed, their mean, min and max (converged, fitted runs only)."""
    out: dict[tuple[float, str], dict] = {}
    for d in records:
        if not (d.get("success") and "decay" in d):
            continue
        g = out.setdefault((float(d["radius"]), d["law"]), {"seeds": [], "p": []})
        if d.get("seed", 0) not in g["seeds"]:
            g["seeds"].append(d.get("seed", 0))
            g["p"].append(float(d["decay"]["p"]))
    for g in out.values():
        g.update(n=len(g["p"]), mean=float(np.mean(g["p"])), min=min(g["p"]), max=max(g["p"]))
    return out


def _spread(g: dict | None) -> str:
    if g is None or g["n"] < 2:
        return "1 seed" if g else "–"
    return f"{g['mean']:.3f} ({g['min']:.3f}–{g['max']:.3f}, {g['n']} seeds)"


def _p(d: dict | None) -> str:
    if d is None:
        return "not run"
    if not d.get("success"):
        return f"failed ({d.get('message', '')[:60]})"
    if "decay" not in d:
        return f"no fit ({d.get('decay_error', '')[:60]})"
    dec = d["decay"]
    lo, hi = dec["p_ci"]
    return f"{dec['p']:.2f} [{lo:.2f}, {hi:.2f}]"


def _ppc(d: dict | None) -> str:
    return f"{d['decay']['p_power_plus_constant']:.2f}" if d and "decay" in d else "–"


def _cost(d: dict | None) -> str:
    if d is None:
        return "–"
    return (f"{d['minimize_cpu_s']:.0f} s / {d['minimize_wall_s']:.0f} s, "
            f"{(d.get('peak_rss_mb') or float('nan')) / 1024:.1f} GB")


def decay_table(records: list[dict]) -> str:
    """Markdown table: per radius, the exponent p (σ ∝ r⁻ᵖ) with its 95 % interval for each law,
    the power + constant exponents, the Lamé values over the same bins, and the solver's cost."""
    rows = ["| R | nodes | exponential: p [95 %] | exp. power + constant | exp. p over seeds (range) | "
            "linear `50*x`: p [95 %] | lin. power + constant | lin. p over seeds (range) | "
            "Lamé (pure power, same bins) | Lamé power + constant | "
            "rel. residual exp / lin | CPU / wall, peak RSS (exp; lin) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    spread = realisations(records)
    for radius, laws in sorted(_by_radius(records).items()):
        e, lin = laws.get("exponential"), laws.get("linear")
        some = e or lin
        lame = (e if e and "lame" in e else lin if lin and "lame" in lin else None)
        lp = f"{lame['lame']['p']:.2f}" if lame else "–"
        lpc = f"{lame['lame']['p_power_plus_constant']:.2f}" if lame else "–"
        rr = " / ".join(f"{d['relative_residual']:.1e}" if d else "–" for d in (e, lin))
        rows.append(f"| {radius:g} | {some['nodes']:,} | {_p(e)} | {_ppc(e)} | "
                    f"{_spread(spread.get((radius, 'exponential')))} | {_p(lin)} | {_ppc(lin)} | "
                    f"{_spread(spread.get((radius, 'linear')))} | {lp} | "
                    f"{lpc} | {rr} | {_cost(e)}; {_cost(lin)} |")
    return "\n".join(rows) + "\n"


def decay_figure(records: list[dict], path: str | Path) -> Path:
    """Exponent p against R: each law with its 95 % interval, the Lamé pure-power value of each
    geometry over the same bins, and r⁻² / r⁻³ for reference. Written atomically (PNG)."""
    import io
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    by = _by_radius(records)
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    for law, colour, shift in (("exponential", "C3", -0.3), ("linear", "C0", 0.3)):
        pts = [(r, laws[law]["decay"]) for r, laws in sorted(by.items()) if law in laws and "decay" in laws[law]]
        if pts:
            rr = np.array([r for r, _ in pts]) + shift
            p = np.array([d["p"] for _, d in pts])
            err = np.array([[d["p"] - d["p_ci"][0], d["p_ci"][1] - d["p"]] for _, d in pts]).T
            ax.errorbar(rr, p, yerr=err, fmt="o-", color=colour, capsize=3, label=f"{law} springs ({LAWS[law]})")
        seeds = [(r, g["p"]) for (r, lw), g in sorted(realisations(records).items()) if lw == law and g["n"] > 1]
        if seeds:
            ax.plot([r + shift for r, ps in seeds for _ in ps], [v for _, ps in seeds for v in ps], "x",
                    color=colour, ms=5, label=f"{law}: each network seed")
    lame = [(r, next(d for d in laws.values() if "lame" in d)["lame"]["p"]) for r, laws in sorted(by.items())
            if any("lame" in d for d in laws.values())]
    if lame:
        ax.plot([r for r, _ in lame], [p for _, p in lame], "s--", color="k", mfc="none",
                label="Lamé, same geometry and bins")
    for level in (2, 3):
        ax.axhline(level, color="0.7", lw=0.8, zorder=0)
    ax.set_xlabel("sphere radius R (lattice units)")
    ax.set_ylabel("decay exponent p  (σ_rr ∝ r⁻ᵖ)")
    if records:
        d0 = records[0]
        ax.set_title(f"Pinned sphere, {100 * d0['contraction']:g} %, cell {d0['cell_radius']:g}, "
                     f"L_f = {d0['fiber_length']}: seed {d0['seed']} with 95 % interval, x each seed", fontsize=8)
    ax.legend(fontsize=8, loc="center right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130)
    plt.close(fig)
    path = Path(path)
    write_atomic(path, buf.getvalue())
    return path


def update_doc(records: list[dict], doc: str | Path) -> bool:
    """Replace the table between the decay-vs-radius markers of ``doc`` by :func:`decay_table`;
    True when the file changed. Refuses a document without the markers."""
    doc = Path(doc)
    text = doc.read_text()
    if TABLE_START not in text or TABLE_END not in text:
        raise DomainError(f"{doc} has no {TABLE_START} ... {TABLE_END} block")
    head, rest = text.split(TABLE_START, 1)
    _, tail = rest.split(TABLE_END, 1)
    new = f"{head}{TABLE_START}\n{decay_table(records)}{TABLE_END}{tail}"
    if new != text:
        write_atomic(doc, new)
    return new != text


def cost_scaling(records: list[dict], key: str = "minimize_cpu_s") -> dict[str, float]:
    """Per law and malloc setting, the exponent a of ``key`` (CPU or wall seconds) ∝ N^a over the
    converged runs (N = free nodes; least squares in log-log; needs two radii with the same
    setting: the system time differs between them); the folder's own runs only, not a sweep's."""
    out = {}
    for law in LAWS:
        for malloc in sorted({d.get("malloc", "default") for d in records}):
            rows = [d for d in records if d["law"] == law and d["success"] and d.get("malloc", "default") == malloc
                    and "source" not in d]      # sweep tasks ran two at a time: not comparable
            if len({d["radius"] for d in rows}) >= 2:
                n = np.log([d["free_nodes"] for d in rows])
                t = np.log([d[key] for d in rows])
                out[f"{law} (malloc {malloc})"] = round(float(np.polyfit(n, t, 1)[0]), 2)
    return out


def _load_steps(d: dict) -> str:
    s = d.get("solver", {})
    loads, its = s.get("loads"), s.get("step_iterations")
    if loads and its and len(loads) == len(its):
        return ", ".join(f"{a:g} ({b})" for a, b in zip(loads, its))
    return str(s.get("iterations", "–"))


def _split(d: dict) -> str:
    s = d.get("solver", {})
    parts, label = (s["timings_all_steps"], "all steps") if s.get("timings_all_steps") else (s.get("timings", {}), "final step")
    return (f"R = {d['radius']:g} {d['law']} seed {d.get('seed', 0)} ({label}): "
            + ", ".join(f"{k} {v:.0f}" for k, v in parts.items() if k != "peak_memory_mb" and v))


def benchmark_page(records: list[dict]) -> str:
    """The benchmark page of the large pinned spheres, from the stored records: per
    run the size, outcome, load path, CPU, wall, peak RSS, load average and the command."""
    rows = ["| R | law | seed | nodes (free) | success | rel. residual | max local residual | load steps (Newton its) "
            "| CPU s | wall s | peak RSS GB | load avg start → end | BLAS threads | malloc |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for d in records:
        la = d.get("load_average_start_end") or ["?", "?"]
        seed = f"{d.get('seed', 0)}" + (" (sweep)" if "source" in d else "")
        rows.append(f"| {d['radius']:g} | {d['law_expression']} | {seed} | {d['nodes']:,} ({d['free_nodes']:,}) | "
                    f"{'yes' if d['success'] else 'NO: ' + d['message'][:80]} | {d['relative_residual']:.1e} | "
                    f"{d['max_local_residual']:.1e} | {_load_steps(d)} | {d['minimize_cpu_s']:.0f} | "
                    f"{d['minimize_wall_s']:.0f} | {(d.get('peak_rss_mb') or float('nan')) / 1024:.1f} | "
                    f"{la[0]} → {la[1]} | {d.get('blas_threads') or 'unset'} | {d.get('malloc', 'default')} |")
    lines = ["# Pinned sphere beyond the paper's size", "",
             "Generated by `python -m lattice.bench.decay render` from the run records in `docs/decay/` "
             "(one per radius and law, written by `nice -n 10 python -m lattice.bench.decay run --radius R "
             "--law LAW --out docs/decay`). Scene: `lattice.scenes.pinned_sphere(R, 0.55, cell_radius=5.1, "
             "fiber_length=22, seed=0, probes=0)`; CPU = user + system time of the process for build and "
             "minimisation (`resource.getrusage`), wall = the same span; peak RSS of the process. "
             "malloc `heap, freed memory kept`: the run was started with `--keep-freed-memory` "
             "(`lattice._lib.memory.keep_freed_memory`).", "",
             "Split of the minimisation by part (wall seconds, from the solver's timings; over all load "
             "steps where the record has them, else the final step): "
             + "; ".join(_split(d) for d in records) + ".", "",
             "Records `(sweep)`: one task of `nsim scene sweep lattice.bench.decay:decay_record --seeds 0 1 "
             "--radius R --set law=exponential,linear --jobs 2 --out docs/decay/sweep-RR` (two tasks at a "
             "time, one per core, each worker with freed memory kept).", "",
             f"Machine: {records[0].get('machine', '?') if records else '?'}, shared with other jobs "
             "(load averages per row).", "", *rows, ""]
    for key, name in (("minimize_cpu_s", "CPU"), ("minimize_wall_s", "wall")):
        sc = cost_scaling(records, key)
        if sc:
            lines.append(f"{name} time against free nodes over the converged radii: "
                         + ", ".join(f"{k} N^{v}" for k, v in sc.items()) + " (target N^1.3)"
                         + ("." if key != "minimize_wall_s" else
                            ": the runs had different loads (column above), so only the CPU line compares sizes."))
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lattice.bench.decay", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    run = sub.add_parser("run", help="relax one pinned sphere and store its record")
    run.add_argument("--radius", type=float, required=True)
    run.add_argument("--law", choices=list(LAWS), default="exponential")
    run.add_argument("--out", type=Path, required=True)
    run.add_argument("--boot", type=int, default=200)
    run.add_argument("--keep-freed-memory", action="store_true",
                     help="serve allocations from the heap and keep freed pages (lattice._lib.memory.keep_freed_memory)")
    ren = sub.add_parser("render", help="table into the doc and the figure, from the stored records")
    ren.add_argument("folder", type=Path)
    ren.add_argument("--doc", type=Path, default=Path("docs/notes/lattice-runs.md"))
    ren.add_argument("--figure", type=Path, default=Path("docs/decay_vs_radius.png"))
    ren.add_argument("--bench", type=Path, default=Path("docs/benchmarks/lattice-large.md"))
    args = ap.parse_args(argv)
    try:
        if args.cmd == "run":
            load0 = os.getloadavg()
            if args.keep_freed_memory:
                keep_freed_memory()
            t0 = time.perf_counter()

            def progress(load, res):
                print(f"{time.perf_counter() - t0:8.1f} s wall, {_cpu_s():8.1f} s CPU: load {load:.4g} converged in "
                      f"{res.iterations} Newton its, rel. residual {res.relative_residual:.1e}", file=sys.stderr,
                      flush=True)
            rec = decay_record(args.radius, args.law, n_boot=args.boot, callback=progress)
            rec["load_average_start_end"] = [round(load0[0], 2), round(os.getloadavg()[0], 2)]
            path = save_record(rec, args.out)
            print(f"{path}: success={rec['success']} rel={rec['relative_residual']:.2e} "
                  f"p={rec.get('decay', {}).get('p')} cpu={rec['minimize_cpu_s']} s wall={rec['minimize_wall_s']} s")
            return 0 if rec["success"] else 1
        recs = load_records(args.folder)
        if not recs:
            raise DomainError(f"no records in {args.folder}")
        update_doc(recs, args.doc)
        decay_figure(recs, args.figure)
        write_atomic(args.bench, benchmark_page(recs))
        print(f"{len(recs)} records -> {args.doc}, {args.figure}, {args.bench}")
        return 0
    except NsimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
