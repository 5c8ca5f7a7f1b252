"""The catalog page: every law with its expression, regimes, F_eff curve and stability map."""

from __future__ import annotations

import math
from pathlib import Path

import sympy as sp

from ..catalog import CATALOG
from ..errors import NsimError
from ..laws import Law

__all__ = ["catalog_page", "catalog_figures", "FIGURE"]

FIGURE = "catalog-{name}.png"


def _bound(v: float) -> str:
    return "∞" if v == math.inf else "−∞" if v == -math.inf else f"{v:g}"


def catalog_page() -> str:
    from ..symbolic import strong_regime, weak_series
    lines = ["# The catalog of force-extension laws", "",
             "Every entry of `nsim_theory.CATALOG` (`nsim laws`), with its default parameters. The weak regime is "
             "the leading term of the series (`weak_series`), the strong regime the limit b = lim F_eff/σ "
             "(`strong_regime`). Each figure shows F_eff/σ from the exact route with both asymptotes (left) and "
             "the stability map of the float64 methods against 50-digit mpmath (right); both are drawn when "
             "the site is built.", ""]
    for name, entry in CATALOG.items():
        law = Law(name)
        params = ", ".join(f"{k} = {v:g}" for k, v in entry.defaults.items()) or "none"
        lines += [f"## `{name}`", "", entry.description, "",
                  f"$$f(x) = {sp.latex(law.f)}$$", "",
                  f"- parameters: {params}; domain ({_bound(law.domain[0])}, {_bound(law.domain[1])}); "
                  f"k0 = f'(0) = {law.k0:g}; monotonic: {law.validation.monotonic}; network spring: "
                  f"{'yes' if law.validation.stable else 'no (' + law.validation.compression_note + ')'}"]
        try:
            lead = weak_series(law, sp.Rational(1, 2) if name != "cubic" else 1)[0]
            lines.append(f"- weak regime: $F_{{eff}} \\approx {sp.latex(lead.coefficient)}\\,"
                         f"\\sigma^{{{sp.latex(lead.power)}}}$")
        except NsimError as exc:
            lines.append(f"- weak regime: none ({type(exc).__name__}: {exc})")
        st = strong_regime(law)
        if st.stiffness_diverges:
            lines.append(f"- strong regime: $c = {sp.latex(st.c)},\\ q = {sp.latex(st.q)},\\ \\alpha = "
                         f"{sp.latex(st.alpha)},\\ F_{{eff}}/\\sigma \\to b = {sp.latex(st.b)}$")
        else:
            notes = [n for n in st.notes if "time limit" not in n]   # keep what does not depend on speed
            lines.append("- strong regime: none (" + "; ".join(notes) + ")")
        if name != "linear":
            lines += ["", f"![{name}: F_eff/σ and stability map]({FIGURE.format(name=name)})"]
        lines.append("")
    return "\n".join(lines)


def catalog_figures(out: Path, *, points: int = 21) -> list[Path]:
    """One PNG per law (F_eff/σ with asymptotes; stability map of the float64 methods)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ..bench import save_png
    from ..exact import feff_exact
    from ..stability import default_methods, stability_map
    from ..symbolic import strong_regime, weak_series
    float_methods = {k: v for k, v in default_methods(series_orders=(1, 4), mp_dps=()).items()}
    paths = []
    for name in CATALOG:
        if name == "linear":
            continue
        law = Law(name)
        sig = np.logspace(-8, 8, 33)
        lead = weak_series(law, 1)[0]
        curve = {"sigma": sig, "ratio": [float(feff_exact(law, float(s), 20).ratio) for s in sig],
                 "weak": float(lead.coefficient) * sig ** (float(lead.power) - 1), "b": float(strong_regime(law).b)}
        smap = stability_map(law, sigma=np.logspace(-12, 8, points), methods=float_methods, timing_points=2000)
        fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
        a.loglog(curve["sigma"], curve["ratio"], lw=2, label="exact")
        a.loglog(curve["sigma"], curve["weak"], ":", label="weak series (leading)")
        if math.isfinite(curve["b"]):
            a.axhline(curve["b"], ls="--", color="0.4", label=f"b = {curve['b']:.4g}")
        a.set(xlabel="σ", ylabel="F_eff / σ", title=name)
        a.legend(fontsize=7)
        for mname, r in smap.methods.items():
            if np.isfinite(r.rel_error).any():
                b.loglog(smap.sigma, np.clip(np.nan_to_num(r.rel_error, nan=1e3), 1e-17, 1e3), label=mname, lw=1.2)
        b.axhline(smap.tol, color="0.5", lw=0.8)
        b.set(xlabel="σ", ylabel="relative error of F_eff", ylim=(5e-18, 3e3), title="stability map")
        b.legend(fontsize=6, ncol=2)
        fig.tight_layout()
        paths.append(save_png(fig, out / FIGURE.format(name=name)))
    return paths
