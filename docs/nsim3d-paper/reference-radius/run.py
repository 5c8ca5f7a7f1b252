"""The remote reference (SI §2) against its sphere's radius: 4 realisations (seeds 1000-1003,
the paper's fixed count per force), exponential law mu = 50, L_f = 10, one radius per call.

    python docs/nsim3d-paper/reference-radius/run.py 12 16 20.5

writes reference-R<R>.json here (Reference3D.to_dict() plus CPU seconds, wall and peak memory).
The R = 25.5 curve is the paper-preset run's (../ellipsoid-cell/ellipsoid-cell.json, "reference")."""
import json
import pathlib
import resource
import sys
import time

from lattice.nsim import reference_curve

here = pathlib.Path(__file__).parent
for arg in sys.argv[1:]:
    radius = float(arg)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    ref = reference_curve("exponential", radius, 10, range(1000, 1004), mu=50.0)
    out = ref.to_dict() | {"cpu_s": round(time.process_time() - cpu0, 1),
                           "wall_total_s": round(time.perf_counter() - wall0, 1),
                           "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
                           "command": f"python docs/nsim3d-paper/reference-radius/run.py {arg}"}
    (here / f"reference-R{arg}.json").write_text(json.dumps(out, indent=1) + "\n")
    print(arg, out["message"], out["cpu_s"], "s CPU", flush=True)
