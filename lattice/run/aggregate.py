"""A sweep's numbers over seeds: the scalars of a scene summary, flattened, and their mean,
spread and Student-t 95 % interval per parameter set (:func:`aggregate`)."""

from __future__ import annotations

import json
import math
from typing import Any, Iterable, Mapping

__all__ = ["scalars", "aggregate"]

#: top-level keys of a summary that echo the task's inputs and are not aggregated
ECHO_KEYS = ("params", "seed")


def scalars(summary: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """The finite numeric leaves of a scene summary as ``{"a.b": value}`` (bools, lists and
    the top-level ``params`` and ``seed`` echo left out)."""
    out: dict[str, float] = {}
    for k, v in summary.items():
        if not prefix and k in ECHO_KEYS:
            continue
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(scalars(v, key + "."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out[key] = float(v)
    return out


def _stats(values: list[float | None], level: float = 0.95) -> dict:
    """Statistics of the values that are there; ``values`` (None where a seed lacks the scalar) kept."""
    import numpy as np
    from scipy import stats
    x = np.asarray([v for v in values if v is not None], dtype=float)
    n = len(x)
    mean = float(x.mean())
    out = {"n": n, "mean": mean, "std": None, "sem": None, "ci95": None, "values": list(values)}
    if n >= 2:
        std = float(x.std(ddof=1))
        sem = std / math.sqrt(n)
        half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * sem
        out.update(std=std, sem=sem, ci95=[mean - half, mean + half])
    return out


def aggregate(reports: Iterable[Any]) -> list[dict]:
    """Per parameter set: mean, standard deviation, standard error and Student-t 95 %
    interval over seeds of every scalar (:func:`scalars`), from the tasks (objects with
    ``seed``, ``params``, ``result`` and ``success``, as :class:`lattice.run.TaskReport`) that
    have a result and did not report ``success: false``. Each scalar's ``values`` are its
    per-seed values in the order of the set's ``seeds`` (None where a seed lacks it)."""
    groups: dict[str, dict] = {}
    for r in reports:
        key = json.dumps(r.params, sort_keys=True)
        g = groups.setdefault(key, {"params": r.params, "seeds": [], "failed": 0, "unconverged": 0, "per_seed": []})
        if r.result is None:
            g["failed"] += 1
            continue
        if r.success is False:
            g["unconverged"] += 1
            continue
        g["seeds"].append(r.seed)
        g["per_seed"].append(scalars(r.result))
    out = []
    for g in groups.values():
        keys = sorted(set().union(*g["per_seed"])) if g["per_seed"] else []
        out.append({"params": g["params"], "seeds": g["seeds"], "n": len(g["seeds"]), "failed": g["failed"],
                    "unconverged": g["unconverged"],
                    "scalars": {k: _stats([s.get(k) for s in g["per_seed"]]) for k in keys}})
    return out
