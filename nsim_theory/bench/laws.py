"""What a new law costs: construction to its first float64 F_eff, per family (issue 15).

``run(quick=...)`` returns a dict (the rows of the table in docs/numeric.md); ``nsim bench laws``
runs it as a suite:

* ``new_law_ms`` — a law of a family whose shape has been seen before in this process
  (the symbolic work, compiled kernels and the choice of forms are shared), median over
  parameter sets drawn with every float digit;
* ``own_ms`` — the same laws, each prepared on its own: every per-shape cache cleared first,
  so it pays the shape's symbolic work too (what every law paid before plans were shared);
* ``disk_ms`` — the same laws in a process that has seen no law but finds the shape's
  symbolic results in the disk cache (:mod:`nsim_theory.shape_cache`; the other columns are
  measured with the disk cache off);
* ``max_rel_error`` — of those first F_eff values against 30-digit mpmath (``feff_exact``);
* ``property_test_s`` — a property test of ``examples`` laws from
  :func:`nsim_theory.strategies.laws` (derandomized), one F_eff each.
"""

from __future__ import annotations

import math
import platform
import statistics
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import Suite, table

__all__ = ["SUITE", "run", "render", "clear_shape_caches", "FAMILY_DRAWS"]


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


#: full-precision parameter draws per family (the ranges of nsim_theory.strategies)
FAMILY_DRAWS: dict[str, Callable[[np.random.Generator], dict[str, float]]] = {
    "exponential": lambda r: {"k0": _log_uniform(r, 0.1, 10), "mu": _log_uniform(r, 0.5, 50)},
    "wlc": lambda r: {"k0": _log_uniform(r, 0.1, 10), "L": _log_uniform(r, 0.3, 3)},
    "polynomial": lambda r: {"k0": _log_uniform(r, 0.1, 10), "a2": float(r.uniform(0, 2)),
                             "a3": float(r.uniform(0.1, 2)), "a5": float(r.uniform(0, 1))},
    "powerlaw_buckling": lambda r: {"k0": _log_uniform(r, 0.1, 10), "n": float(r.uniform(2, 4)),
                                    "fb": _log_uniform(r, 2, 8)},
}


def clear_shape_caches() -> None:
    """Forget every per-shape cache (forms, kernels, plans, parsed strings): a cold start."""
    from .. import forms, laws, numeric, strategies
    for fn in (forms.form_of, laws._parse, laws._sup_limit, numeric._kernel_forms, numeric._kernel_exprs,
               numeric._tree_closed_form, numeric._taylor_program, strategies.law_from_family):
        fn.cache_clear()
    numeric._PLANS.clear()
    numeric._STRING_LAWS.clear()


def _first_feff(family: str, params: dict) -> tuple[float, float, Any]:
    from ..numeric import evaluate
    from ..strategies import law_from_family
    t0 = time.perf_counter()
    law = law_from_family(family, **params)
    t1 = time.perf_counter()
    value = float(evaluate(law, np.array([1.0])).feff[0])
    t2 = time.perf_counter()
    return t1 - t0, t2 - t0, (law, value)


def run(quick: bool = False, seed: int = 0) -> dict:
    """Per family: new law to first F_eff, shared shape vs on its own; and a property test."""
    import os
    import tempfile

    from .. import shape_cache
    from ..exact import feff_exact
    rng = np.random.default_rng(seed)
    was = shape_cache.enabled()
    shape_cache.enabled(False)
    try:
        rows = _rows(rng, 3 if quick else 8, feff_exact)
        with tempfile.TemporaryDirectory() as tmp:
            old_env = os.environ.get("NSIM_CACHE_DIR")
            os.environ["NSIM_CACHE_DIR"] = tmp
            shape_cache.enabled(True)
            try:
                for family, draw in FAMILY_DRAWS.items():
                    p = rows[family].pop("_sets")
                    clear_shape_caches()
                    _first_feff(family, p[0])           # fills the disk cache
                    times = []
                    for q in p[1:]:
                        clear_shape_caches()
                        times.append(_first_feff(family, q)[1])
                    rows[family]["disk_ms"] = 1e3 * statistics.median(times)
            finally:
                shape_cache.enabled(False)
                if old_env is None:
                    os.environ.pop("NSIM_CACHE_DIR", None)
                else:
                    os.environ["NSIM_CACHE_DIR"] = old_env
        examples = 20 if quick else 100
        prop = _property_test(examples)
    finally:
        shape_cache.enabled(was)
    return {"families": rows, "property_test_s": prop, "examples": examples,
            "machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "quick": quick}


def _rows(rng: np.random.Generator, per_family: int, feff_exact) -> dict:
    rows = {}
    for family, draw in FAMILY_DRAWS.items():
        sets = [draw(rng) for _ in range(per_family + 1)]
        own, own_law = [], []
        for p in sets[1:]:
            clear_shape_caches()
            t_law, t_all, _ = _first_feff(family, p)
            own.append(t_all)
            own_law.append(t_law)
        clear_shape_caches()
        _first_feff(family, sets[0])           # the shape is seen once
        new, new_law, worst = [], [], 0.0
        for p in sets[1:]:
            t_law, t_all, (law, value) = _first_feff(family, p)
            new.append(t_all)
            new_law.append(t_law)
            ref = float(feff_exact(law, 1.0, digits=30).feff)
            worst = max(worst, abs(value - ref) / ref)
        rows[family] = {"laws": per_family, "own_ms": 1e3 * statistics.median(own),
                        "own_law_ms": 1e3 * statistics.median(own_law),
                        "new_law_ms": 1e3 * statistics.median(new), "new_law_construct_ms": 1e3 * statistics.median(new_law),
                        "max_rel_error": worst, "_sets": sets}
    return rows


def _property_test(examples: int) -> float:
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from ..numeric import evaluate
    from ..strategies import laws, stresses

    @settings(max_examples=examples, derandomize=True, database=None, deadline=None,
              suppress_health_check=list(HealthCheck))
    @given(laws(), st.data())
    def prop(law, data):
        sigma = data.draw(stresses(law, min_value=1e-6, max_value=1e4))
        assert evaluate(law, np.array([sigma])).feff[0] > 0

    clear_shape_caches()
    t = time.perf_counter()
    prop()
    return time.perf_counter() - t


def render(res: dict, out: Path) -> str:
    """The per-family table (milliseconds, medians) and the property-test time."""
    rows = [[fam, r["laws"], f"{r['own_ms']:.0f}", f"{r.get('disk_ms', float('nan')):.0f}",
             f"{r['new_law_ms']:.1f}", f"{r['new_law_construct_ms']:.1f}", f"{r['max_rel_error']:.1e}"]
            for fam, r in res["families"].items()]
    return "\n".join([
        "New law of a family to its first float64 F_eff (ms, median over parameter sets drawn with every",
        "float digit): prepared on its own (every per-shape cache cleared), from the disk cache in a",
        "fresh state, and with the family's shape already seen in this process.", "",
        table(rows, ["family", "laws", "on its own", "shape from disk", "shape shared", "of which Law()",
                     "max rel. error vs mpmath"]), "",
        f"Property test over `strategies.laws()`: {res['examples']} examples in {res['property_test_s']:.1f} s."])


SUITE = Suite("laws", "New-law cost (issue 15)", run, render,
              "construction to first F_eff per family, shared shape vs on its own; a property test")
