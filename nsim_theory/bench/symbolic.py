"""The ``symbolic`` suite: cost and accuracy of the sympy side per catalog law.

Per law, cold (caches cleared): the weak-regime series through sigma^(5/2) (accuracy: its
relative error against 30-digit F_eff at sigma = 1e-4), the closed-form chain (accuracy:
worst relative error against 30-digit F_eff at sigma = 1e-3, 1, 1e3; none where sympy
finds no closed form) and the strong-regime limits (time only). Plus the general law of SI
Eq. 17 to growing orders (time and number of terms).
"""

from __future__ import annotations

import time
from pathlib import Path

import mpmath
import sympy as sp

from ..catalog import CATALOG
from . import Suite, speed_accuracy_chart, table

__all__ = ["SUITE", "run", "render"]

LAWS = [n for n in CATALOG if n != "linear"]


def _cold(fn_name: str) -> None:
    from .. import symbolic
    cached = getattr(symbolic, fn_name, None)
    if cached is not None and hasattr(cached, "cache_clear"):
        cached.cache_clear()


def _rel(a, b) -> float:
    return float(abs(a - b) / abs(b))


def run(quick: bool = False) -> dict:
    from ..exact import feff_exact
    from ..laws import Law
    from ..symbolic import SIGMA, closed_chain, strong_regime, weak_series
    order = sp.Rational(3, 2) if quick else sp.Rational(5, 2)
    rows = []
    for name in LAWS:
        law = Law(name)
        row = {"law": name}
        _cold("_weak_series_cached")
        t0 = time.perf_counter()
        terms = weak_series(law, order)
        row["series_s"] = time.perf_counter() - t0
        with mpmath.workdps(40):
            s = mpmath.mpf("1e-4")
            total = sum(mpmath.mpf(str(sp.N(t.coefficient, 40))) * s ** mpmath.mpf(str(sp.N(t.power, 40)))
                        for t in terms)
            row["series_error"] = _rel(total, feff_exact(law, "1e-4", 30).feff)
        row["series_terms"] = len(terms)
        _cold("_closed_form_cached")
        t0 = time.perf_counter()
        cf = closed_chain(law)
        row["closed_s"] = time.perf_counter() - t0
        row["closed"] = cf.feff is not None
        row["closed_error"] = None
        if cf.feff is not None:
            fn = sp.lambdify(SIGMA, cf.feff, "mpmath")
            with mpmath.workdps(40):
                row["closed_error"] = max(_rel(fn(mpmath.mpf(v)), feff_exact(law, v, 30).feff)
                                          for v in ("1e-3", "1", "1e3"))
        _cold("_strong_cached")
        t0 = time.perf_counter()
        st = strong_regime(law)
        row["strong_s"] = time.perf_counter() - t0
        row["b"] = str(st.b)
        rows.append(row)
    general = []
    for o in (["1/2", "3/2"] if quick else ["1/2", "3/2", "5/2", "7/2"]):
        _cold("_weak_series_cached")
        t0 = time.perf_counter()
        terms = weak_series(None, sp.Rational(o))
        general.append({"order": o, "seconds": time.perf_counter() - t0, "terms": len(terms),
                        "chars": sum(len(str(t.coefficient)) for t in terms)})
    return {"order": str(order), "rows": rows, "general": general}


def render(res: dict, out: Path) -> str:
    pts = []
    for r in res["rows"]:
        pts.append({"method": f"weak series to σ^{res['order']} (at σ = 1e-4)", "group": r["law"],
                    "seconds": r["series_s"], "error": r["series_error"]})
        if r["closed_error"] is not None:
            pts.append({"method": "closed form (worst of σ = 1e-3, 1, 1e3)", "group": r["law"],
                        "seconds": r["closed_s"], "error": r["closed_error"]})
    speed_accuracy_chart(pts, out / "symbolic_speed_accuracy.png", title="sympy side: time vs accuracy (cold caches)",
                         xlabel="seconds (one call, caches cleared)", ylabel="relative error vs 30-digit F_eff",
                         floor=1e-32)
    rows = [[r["law"], f"{r['series_s']:.2f}", r["series_terms"], f"{r['series_error']:.1e}", f"{r['closed_s']:.2f}",
             "yes" if r["closed"] else "no", "-" if r["closed_error"] is None else f"{r['closed_error']:.1e}",
             f"{r['strong_s']:.2f}", f"`{r['b']}`"] for r in res["rows"]]
    gen = [[g["order"], f"{g['seconds']:.2f}", g["terms"], g["chars"]] for g in res["general"]]
    return "\n".join([
        "Each timing is one call with the function's cache cleared. Accuracy against `feff_exact` at 30 digits.", "",
        table(rows, ["law", f"series to σ^{res['order']} (s)", "terms", "series error at σ=1e-4", "closed chain (s)",
                     "closed form", "closed-form error", "strong regime (s)", "b"]),
        "", "## General law (SI Eq. 17, symbolic coefficients)", "",
        table(gen, ["order", "seconds", "terms", "characters of the coefficients"]),
        "", "![speed vs accuracy](symbolic_speed_accuracy.png)"])


SUITE = Suite("symbolic", "Symbolic side benchmark (sympy)", run, render,
              "weak series, closed forms and strong-regime limits per law: cold time and accuracy")
