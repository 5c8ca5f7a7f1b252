"""The ``verdicts`` suite of ``nsim bench``: what the 3D verdicts cost from an empty cache.

Every scene the 3D claims need runs at the ``default`` preset for seeds 0-4 (``--quick``: the
``quick`` preset, seeds 0-1) into a fresh cache and record folder, scene after scene, each scene's
seeds as :func:`lattice.run.run_scene_sweep` runs them on the machine's cores (at most two at
once: the first seed alone fills the cache with the reference curve and the macro box, the others
then run side by side; the seed-independent reference curve runs once, its realisations on the
cores); then the verdicts are judged from the records. The times are wall seconds per scene, the
CPU seconds of the processes, and the judging.
"""

from __future__ import annotations

import os
import resource
import shutil
import tempfile
import time
from pathlib import Path

from nsim_theory.bench import Suite, table

from ..run import run_scene_sweep
from ..verdicts import scenes_needed, verdicts_from_records
from .suites import machine_info

__all__ = ["run_verdicts", "render_verdicts", "VERDICTS"]


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def run_verdicts(quick: bool = False, jobs: int | None = None) -> dict:
    """Time the records and the verdicts of one preset from an empty cache (``jobs``: processes at
    once, default the CPU count, at most 2)."""
    preset, seeds = ("quick", [0, 1]) if quick else ("default", [0, 1, 2, 3, 4])
    jobs = jobs or min(2, os.cpu_count() or 1)
    per_scene: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="nsim-bench-verdicts-") as tmp:
        records, cache = Path(tmp) / "records", Path(tmp) / "cache"
        t0, c0 = time.perf_counter(), _cpu_s()
        for scene in scenes_needed():
            start = time.perf_counter()
            out = Path(tmp) / "sweeps" / scene
            once = scene == "reference-curve"          # its realisations' seeds are fixed
            result = run_scene_sweep(scene, preset, seeds=seeds[:1] if once else seeds, out=out, cache_dir=cache,
                                     workers=jobs if once else 1, jobs=1 if once else jobs, command="nsim bench")
            failed = [t for t in result.tasks if t.status == "failed"]
            if failed:
                raise RuntimeError(f"{scene} seed {failed[0].seed} failed: {failed[0].message}")
            shutil.copytree(out / "records", records, dirs_exist_ok=True)
            per_scene[scene] = time.perf_counter() - start
        t_runs, cpu = time.perf_counter(), _cpu_s() - c0
        verdicts = verdicts_from_records(records, [preset])
        t_judge = time.perf_counter() - t_runs
    counts = {k: sum(v.verdict == k for v in verdicts) for k in ("holds", "deviates", "undecided")}
    return {"preset": preset, "seeds": seeds, "jobs": jobs, "per_scene_s": per_scene, "records_s": t_runs - t0,
            "records_cpu_s": cpu, "judge_s": t_judge, "verdicts": counts, "machine": machine_info(),
            "load_average_at_end": list(os.getloadavg()) if hasattr(os, "getloadavg") else None}


def render_verdicts(res: dict, out) -> str:
    rows = [[scene, f"{s:.1f}"] for scene, s in res["per_scene_s"].items()]
    rows.append(["judging the claims from the records", f"{res['judge_s']:.1f}"])
    rows.append(["**total**", f"**{res['records_s'] + res['judge_s']:.1f}**"])
    return "\n".join([f"Preset `{res['preset']}`, seeds {', '.join(map(str, res['seeds']))}, from an empty cache, "
                      f"{res['jobs']} processes at once (the reference curve once: its realisations' seeds are "
                      f"fixed); {res['records_cpu_s']:.0f} CPU seconds for the records; verdicts: "
                      + ", ".join(f"{n} {k}" for k, n in res["verdicts"].items()) + ".", "",
                      table(rows, ["part", "wall s"])])


VERDICTS = Suite("verdicts", "3D verdicts from an empty cache", run_verdicts, render_verdicts,
                 "every scene the 3D claims need, default preset, 5 seeds, then the verdicts from the records")
