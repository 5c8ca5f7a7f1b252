"""The figures of the 3D verdicts page, drawn from the stored records when the site is built:
Fig. 3e (σ_NSIM against σ_true, the along probes of every seed, the nonlinear regime marked) and
the decays of Fig. 3f and SI Fig. 7e (true, NSIM and the linear control, binned means of every seed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .evaluate import load_records, presets_in
from .measures import NONLINEAR_RATIO, edges_of, probes_of

__all__ = ["FIGURES_FOLDER", "figure_names", "write_figures"]

#: where the figures go, relative to the docs folder
FIGURES_FOLDER = "verdicts-3d"


def figure_names(preset: str) -> dict[str, str]:
    """The figures of one preset by what they show (paths relative to the docs folder)."""
    return {"fig3e": f"{FIGURES_FOLDER}/fig3e-{preset}.png", "decays": f"{FIGURES_FOLDER}/decays-{preset}.png"}


def _binned(r: np.ndarray, s: np.ndarray, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    idx = np.digitize(r, edges) - 1
    rc, mean = [], []
    for b in range(len(edges) - 1):
        m = (idx == b) & np.isfinite(s)
        if m.sum():
            rc.append(float(np.exp(np.mean(np.log(r[m])))))
            mean.append(float(np.mean(s[m])))
    return np.array(rc), np.array(mean)


def _fig3e(ax, recs) -> None:
    lo, hi = np.inf, 0.0
    for rec in recs:
        p = probes_of(rec)
        along = (p.cls == "along") & p.ok & (p.sigma_true > 0)
        strong = along & (p.ratio >= NONLINEAR_RATIO)
        ax.loglog(p.sigma_true[along & ~strong], p.sigma_nsim[along & ~strong], "o", ms=3, mfc="none", color="0.6")
        ax.loglog(p.sigma_true[strong], p.sigma_nsim[strong], "o", ms=3, color="C3")
        if along.any():
            lo = min(lo, float(p.sigma_true[along].min()))
            hi = max(hi, float(p.sigma_true[along].max()))
    if hi > 0:
        x = np.geomspace(lo, hi, 2)
        ax.loglog(x, x, "k-", lw=0.8)
        ax.fill_between(x, x / 2, x * 2, color="0.9", zorder=0)
    ax.set_xlabel("true stress σ_true")
    ax.set_ylabel("σ_NSIM")
    ax.set_title(f"Fig. 3e: along probes, {len(recs)} seeds\n"
                 f"red: k_lin ≥ {NONLINEAR_RATIO:g} k0; grey band: within ×2",
                 fontsize=9)


def _decay(ax, recs, scene: str) -> None:
    for i, rec in enumerate(recs):
        p = probes_of(rec)
        sel = (p.cls == "along") if scene == "ellipsoid-cell" else np.ones(len(p.r), dtype=bool)
        edges = edges_of(p.r[sel])
        curves = [("true", p.sigma_true, sel, "C0"), ("NSIM", p.sigma_nsim, sel & p.ok, "C3")]
        if p.linear_stress is not None:
            curves.append(("linear springs", p.linear_stress, sel, "0.5"))
        for name, s, m, color in curves:
            rc, mean = _binned(p.r[m], s[m], edges)
            keep = mean > 0
            ax.loglog(rc[keep], mean[keep], "-o", ms=2, lw=0.8, color=color, label=name if i == 0 else None)
    ax.set_xlabel("r (reference frame)")
    ax.set_ylabel("binned mean stress")
    ax.set_title(("Fig. 3f: along the axis" if scene == "ellipsoid-cell" else "SI Fig. 7e: every probe")
                 + f" ({len(recs)} seeds)")
    ax.legend(fontsize=7)


def write_figures(records: str | Path, docs: str | Path) -> list[Path]:
    """Draw every preset's figures from the records under ``records`` into ``docs``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for preset in presets_in(records):
        recs = load_records(records, preset, ["ellipsoid-cell", "pinned-sphere"])
        names = figure_names(preset)
        if "ellipsoid-cell" in recs:
            fig, ax = plt.subplots(figsize=(4.5, 4.2))
            _fig3e(ax, recs["ellipsoid-cell"])
            written.append(_save(fig, Path(docs) / names["fig3e"]))
        panels = [s for s in ("ellipsoid-cell", "pinned-sphere") if s in recs]
        if panels:
            fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 4.0), squeeze=False)
            for ax, scene in zip(axes[0], panels):
                _decay(ax, recs[scene], scene)
            written.append(_save(fig, Path(docs) / names["decays"]))
    return written


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
