"""What a new law costs: construction to its first float64 F_eff, per family.

``run(quick=...)`` returns a dict (the tables of docs/numeric.md); ``nsim bench laws`` runs it
as a suite. Per family, on the same full-precision parameter draws, side by side:

* ``own_ms`` (*before*: without the family's plan) — each law prepared on its own: every
  per-shape cache cleared and the disk cache off, so it pays its shape's symbolic work;
* ``disk_ms`` (*after*: with the family's plan, new process) — no shape in memory, the shape's
  symbolic results found in the disk cache (:mod:`nsim_theory.shape_cache`);
* ``new_law_ms`` (*after*: with the family's plan, family known) — another law of a family whose
  shape this process has prepared (forms, compiled kernels and the choice of forms shared);
* ``max_rel_error`` — of the shared-shape first F_eff values against 30-digit mpmath.

``property`` times :func:`property_test` (100 laws from :func:`nsim_theory.strategies.laws`,
derandomized; F_eff finite, positive and increasing over a few stresses of each) in three
states: ``cold`` (no shape known, an empty disk cache: the first run ever), ``disk`` (a new
process, the disk cache filled) and ``shared`` (every shape known, every law new); medians of
repeats.
"""

from __future__ import annotations

import math
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import Suite, table

__all__ = ["SUITE", "run", "render", "clear_shape_caches", "clear_law_caches", "property_test", "FAMILY_DRAWS"]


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


def clear_law_caches() -> None:
    """Forget every law and its plan, keep what is shared per shape (a new law of a known family)."""
    from .. import existence, strategies
    from ..numeric import evaluator, preparation
    strategies.law_from_family.cache_clear()
    existence.knl_profile.cache_clear()
    preparation.clear_plans()
    evaluator.clear_string_laws()


def clear_shape_caches() -> None:
    """Forget every per-shape cache (forms, kernels, plans, parsed strings) and every law: a cold start."""
    from .. import domain, existence, forms, laws
    from ..numeric import closed, edge, kernels, series
    forms.form_of.cache_clear()
    edge.stable_near_zero.cache_clear()
    for module in (laws, kernels, closed, series, domain, existence):
        module.clear_shape_caches()
    clear_law_caches()


def _first_feff(family: str, params: dict) -> tuple[float, float, Any]:
    """(seconds to the Law, seconds to its first F_eff, (law, value)) for a new law of ``family``."""
    from ..numeric import evaluate
    from ..strategies import law_from_family
    t0 = time.perf_counter()
    law = law_from_family(family, **params)
    t1 = time.perf_counter()
    value = float(evaluate(law, np.array([1.0])).feff[0])
    t2 = time.perf_counter()
    return t1 - t0, t2 - t0, (law, value)


def run(quick: bool = False, seed: int = 0) -> dict:
    """Per family: new law to first F_eff before (on its own) and after (shape on disk, shape
    shared), on the same draws; and the 100-example property test in three process states."""
    from .. import shape_cache
    from ..exact import feff_exact
    rng = np.random.default_rng(seed)
    per_family = 3 if quick else 8
    sets = {family: [draw(rng) for _ in range(per_family + 1)] for family, draw in FAMILY_DRAWS.items()}
    rows: dict[str, dict] = {}
    with shape_cache.using(None):
        for family, p in sets.items():
            own, own_law = [], []
            for q in p[1:]:
                clear_shape_caches()
                t_law, t_all, _ = _first_feff(family, q)
                own.append(t_all)
                own_law.append(t_law)
            clear_shape_caches()
            _first_feff(family, p[0])           # the shape is seen once
            new, new_law, worst = [], [], 0.0
            for q in p[1:]:
                t_law, t_all, (law, value) = _first_feff(family, q)
                new.append(t_all)
                new_law.append(t_law)
                ref = float(feff_exact(law, 1.0, digits=30).feff)
                worst = max(worst, abs(value - ref) / ref)
            rows[family] = {"laws": per_family, "own_ms": 1e3 * statistics.median(own),
                            "own_law_ms": 1e3 * statistics.median(own_law),
                            "new_law_ms": 1e3 * statistics.median(new),
                            "new_law_construct_ms": 1e3 * statistics.median(new_law),
                            "new_law_runs_ms": [1e3 * t for t in new], "max_rel_error": worst}
    with tempfile.TemporaryDirectory() as tmp, shape_cache.using(tmp):
        for family, p in sets.items():
            clear_shape_caches()
            _first_feff(family, p[0])           # fills the disk cache
            times = []
            for q in p[1:]:
                clear_shape_caches()
                times.append(_first_feff(family, q)[1])
            rows[family]["disk_ms"] = 1e3 * statistics.median(times)
    examples, repeats = 100, 1 if quick else 3
    prop = _property_times(examples, repeats)
    clear_shape_caches()
    return {"families": rows, "property": prop, "examples": examples, "repeats": repeats, "quick": quick,
            "seed": seed}


def property_test(examples: int = 100) -> Callable[[], None]:
    """A derandomized hypothesis test over ``examples`` laws of :func:`nsim_theory.strategies.laws`:
    F_eff finite, positive and increasing over a few stresses of each drawn law."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from ..numeric import evaluate
    from ..strategies import laws, stresses

    @settings(max_examples=examples, derandomize=True, database=None, deadline=None,
              suppress_health_check=list(HealthCheck))
    @given(laws(), st.data())
    def prop(law, data):
        sigma = np.unique(data.draw(st.lists(stresses(law, min_value=1e-6, max_value=1e4), min_size=1,
                                             max_size=6)))
        feff = evaluate(law, sigma).feff
        assert np.all(np.isfinite(feff)) and np.all(feff > 0)
        apart = np.diff(sigma) > 1e-6 * sigma[1:]
        assert np.all(np.diff(feff) >= 0) and np.all(np.diff(feff)[apart] > 0)
    return prop


def _property_times(examples: int, repeats: int) -> dict:
    """Wall seconds of :func:`property_test`, median of ``repeats``: cold (no shape known, an empty
    disk cache), disk (no shape in memory, the disk cache filled by a cold run) and shared (every
    shape in memory, every law new)."""
    from .. import shape_cache
    prop = property_test(examples)

    def timed(clear: Callable[[], None]) -> float:
        clear()
        t = time.perf_counter()
        prop()
        return time.perf_counter() - t
    runs: dict[str, list[float]] = {"cold": [], "disk": [], "shared": []}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeats):
            with shape_cache.using(Path(tmp) / f"cold{r}"):
                runs["cold"].append(timed(clear_shape_caches))
        with shape_cache.using(Path(tmp) / "cold0"):
            for _ in range(repeats):
                runs["disk"].append(timed(clear_shape_caches))
            for _ in range(repeats):
                runs["shared"].append(timed(clear_law_caches))
    return {k: statistics.median(v) for k, v in runs.items()} | {"runs": runs}


def render(res: dict, out: Path) -> str:
    """The per-family table (milliseconds, medians) and the property-test times."""
    rows = [[fam, r["laws"], f"{r['own_ms']:.0f}", f"{r['disk_ms']:.0f}", f"{r['new_law_ms']:.1f}",
             f"{r['new_law_construct_ms']:.1f}", f"{r['max_rel_error']:.1e}"]
            for fam, r in res["families"].items()]
    p = res["property"]
    n, k = res["examples"], res["repeats"]
    prow = [[state, f"{p[state]:.1f}", f"{1e3 * p[state] / n:.0f}", " ".join(f"{t:.1f}" for t in p["runs"][state])]
            for state in ("cold", "disk", "shared")]
    return "\n".join([
        "New law of a family to its first float64 F_eff (`law_from_family(...)`, then `evaluate(law, [1.0])`;",
        "ms, median over parameter sets drawn with every float digit, the same draws in every column):",
        "*before* = prepared on its own (every per-shape cache cleared, disk cache off); *after* = with the",
        "family's plan: from the disk cache in a fresh process state, or with the shape already prepared in",
        "this process.", "",
        table(rows, ["family", "laws", "before: on its own", "after: shape from disk", "after: shape shared",
                     "of which Law()", "max rel. error vs mpmath"]), "",
        f"Property test over `strategies.laws()` (`nsim_theory.bench.laws.property_test`: {n} examples, "
        "derandomized; F_eff finite, positive and increasing over up to 6 stresses of each law), "
        f"wall seconds, median of {k}: *cold* = no shape known and an empty disk cache (a first run ever), "
        "*disk* = a new process with the disk cache filled, *shared* = every shape known, every law new.", "",
        table(prow, ["state", "seconds", "ms per example", "runs (s)"])])


SUITE = Suite("laws", "New-law cost", run, render,
              "new law to first F_eff per family, before (on its own) and after (plan shared or on disk); "
              "the 100-example property test")
