"""The ``verdicts`` suite of ``nsim bench``: what the 3D verdicts cost from an empty cache.

Every scene the 3D claims need runs at the ``default`` preset for seeds 0-4 (``--quick``: the
``quick`` preset, seeds 0-1) into a fresh cache and record folder, one run after the other in this
process, as ``nsim verify --scenes --preset default --seeds 0 1 2 3 4`` does; then the verdicts are
judged from the records. The times are wall seconds per run, their sum per scene, and the judging.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from nsim_theory.bench import Suite, table

from ..verdicts import run_records, verdicts_from_records
from .suites import machine_info

__all__ = ["run_verdicts", "render_verdicts", "VERDICTS"]


def run_verdicts(quick: bool = False) -> dict:
    """Time the records and the verdicts of one preset from an empty cache."""
    preset, seeds = ("quick", [0, 1]) if quick else ("default", [0, 1, 2, 3, 4])
    marks: list[tuple[str, int, float]] = []
    with tempfile.TemporaryDirectory(prefix="nsim-bench-verdicts-") as tmp:
        t0 = time.perf_counter()
        run_records(preset, seeds, Path(tmp) / "records", cache_dir=Path(tmp) / "cache", command="nsim bench",
                    progress=lambda scene, seed: marks.append((scene, seed, time.perf_counter())))
        t_runs = time.perf_counter()
        verdicts = verdicts_from_records(Path(tmp) / "records", [preset])
        t_judge = time.perf_counter() - t_runs
    ends = [m[2] for m in marks[1:]] + [t_runs]
    runs = [{"scene": s, "seed": seed, "seconds": end - start} for (s, seed, start), end in zip(marks, ends)]
    per_scene: dict[str, float] = {}
    for r in runs:
        per_scene[r["scene"]] = per_scene.get(r["scene"], 0.0) + r["seconds"]
    counts = {k: sum(v.verdict == k for v in verdicts) for k in ("holds", "deviates", "undecided")}
    return {"preset": preset, "seeds": seeds, "runs": runs, "per_scene_s": per_scene,
            "records_s": t_runs - t0, "judge_s": t_judge, "verdicts": counts, "machine": machine_info(),
            "load_average_at_end": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}


def render_verdicts(res: dict, out) -> str:
    rows = [[scene, f"{s:.1f}"] for scene, s in res["per_scene_s"].items()]
    rows.append(["judging the claims from the records", f"{res['judge_s']:.1f}"])
    rows.append(["**total**", f"**{res['records_s'] + res['judge_s']:.1f}**"])
    return "\n".join([f"Preset `{res['preset']}`, seeds {', '.join(map(str, res['seeds']))}, from an empty cache "
                      f"(the reference curve once: its realisations' seeds are fixed); verdicts: "
                      + ", ".join(f"{n} {k}" for k, n in res["verdicts"].items()) + ".", "",
                      table(rows, ["part", "wall s"])])


VERDICTS = Suite("verdicts", "3D verdicts from an empty cache", run_verdicts, render_verdicts,
                 "every scene the 3D claims need, default preset, 5 seeds, then the verdicts from the records")
