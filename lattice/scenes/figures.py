"""Figures of ``nsim scene run --figures`` in the manner of the paper's Fig. 3 and SI Figs. 6-8.

A face module (the library computes, this draws): it reads a :class:`lattice.scenes.SceneRun`
and writes PNG files; nothing here is imported by the library.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np

from nsim_theory.atomic import write_atomic

__all__ = ["write_figures"]


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
    for ax in fig.axes:        # log axes: a few plain minor labels on a short axis, none on a long one
        if ax.get_xscale() == "log":
            lo, hi = ax.get_xlim()
            if hi < 10 * lo:
                ax.xaxis.set_minor_locator(LogLocator(subs=(2.0, 3.0, 5.0)))
                ax.xaxis.set_minor_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            else:
                ax.xaxis.set_minor_formatter(NullFormatter())
    with warnings.catch_warnings():     # a layout that cannot fit everything still saves
        warnings.simplefilter("ignore", UserWarning)
        fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    write_atomic(path, buf.getvalue())
    return path


def _reference_panel(ax, ref: dict, theory=None) -> None:
    f = np.asarray(ref["forces"], dtype=float)
    k = np.array([np.nan if v is None else v for v in ref["k_nl"]], dtype=float)
    sp = np.array([np.nan if v is None else v for v in ref["log_spread"]], dtype=float)
    n = [int(v) for v in ref.get("n_curves", [])]
    counts = f"{len(ref['seeds'])} realisations"
    if n and min(n) != max(n):      # adaptive counts, or forces some realisations did not reach
        counts += (f", {min(n)}-{max(n)} per force (adaptive)" if (ref.get("params") or {}).get("rule")
                   else f", {min(n)}-{max(n)} reached each force")
    ax.loglog(f, k, "k.-", label=f"lattice, {counts} (geometric mean)")
    ax.fill_between(f, k * np.exp(-sp), k * np.exp(sp), color="0.8", label="± 1 s.d. over realisations")
    if theory is not None:
        ax.loglog(*theory, "C1--", label="two-spring model of the law (scaled to k0)")
    ax.axhline(ref["k0"], color="0.5", lw=0.8, ls=":")
    ax.set_xlabel("probe force F")
    ax.set_ylabel("k_nl(F)")
    ax.legend(fontsize=7)


def _inferred_panel(ax, a: dict, title: str) -> None:
    st, sn, th = a["probe_sigma_true"], a["probe_sigma_nsim"], a["probe_sigma_theory"]
    ok = np.isfinite(sn) & (st > 0)
    lo, hi = np.nanmin(st[st > 0]), np.nanmax(st)
    x = np.geomspace(lo, hi, 10)
    ax.fill_between(x, x / 2, x * 2, color="C2", alpha=0.2, label="factor 2")
    ax.loglog(x, x, "C2-", lw=0.8)
    ax.loglog(st[ok], sn[ok], "C3.", ms=4, label="NSIM, lattice reference")
    okt = np.isfinite(th) & (st > 0)
    ax.loglog(st[okt], th[okt], "C0x", ms=3, alpha=0.5, label="NSIM, law's exact F_eff")
    ax.set_xlabel("true local stress σ_true")
    ax.set_ylabel("inferred σ_NSIM")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)


def _decay_panel(ax, res: dict, a: dict) -> None:
    m = res["metrics"]
    for key, style, label in (("decay_true", "ko-", "true σ (bin means)"), ("decay_nsim", "C3s-", "NSIM σ")):
        d = m.get(key)
        if d and d["r_bins"]:
            r = np.array([np.nan if v is None else v for v in d["r_bins"]], dtype=float)
            s = np.array([np.nan if v is None else v for v in d["mean"]], dtype=float)
            ok = np.isfinite(s) & (s > 0)
            ax.loglog(r[ok], s[ok], style, ms=4, label=f"{label}: p = {d['p']:.2f}" if d["p"] is not None else label)
    d = m["decay_true"]
    r = np.array([np.nan if v is None else v for v in d["r_bins"]], dtype=float)
    s = np.array([np.nan if v is None else v for v in d["mean"]], dtype=float)
    ok = np.isfinite(s) & (s > 0)
    if ok.any():
        r0, s0 = r[ok][0], s[ok][0]
        rr = np.geomspace(np.nanmin(r), np.nanmax(r), 20)
        ax.loglog(rr, s0 * (rr / r0) ** -2, "0.5", ls="--", lw=0.8, label="r⁻²")
        ax.loglog(rr, s0 * (rr / r0) ** -3, "0.5", ls=":", lw=0.8, label="r⁻³")
        lame = res.get("lame", {}).get("lame")
        if lame:
            lam = lame["A"] + lame["B"] / rr ** 3
            lam0 = lame["A"] + lame["B"] / r0 ** 3
            ax.loglog(rr, s0 * lam / lam0, "C0-", lw=1, label=f"Lamé A + B/r³ (shape; p = {res['decay_exponent_lame']:.2f})")
        if "linear_stress" in a:
            lin = res.get("linear_control", {}) or {}
            dl = lin.get("decay")
            if dl:
                rl = np.array([np.nan if v is None else v for v in dl["r_bins"]], dtype=float)
                sl = np.array([np.nan if v is None else v for v in dl["mean"]], dtype=float)
                okl = np.isfinite(sl) & (sl > 0)
                if okl.any():
                    ax.loglog(rl[okl], sl[okl] * s0 / sl[okl][0], "C1^-", ms=4,
                              label=f"linear springs (scaled; p = {dl['p']:.2f})")
    ax.set_xlabel("distance r (reference frame)")
    ax.set_ylabel("stress")
    ax.legend(fontsize=7)


def write_figures(run, out: Path) -> list[Path]:
    """Write the figures of one scene run to ``out``; returns their paths."""
    plt = _plt()
    out = Path(out)
    res, a = run.to_dict(), run.arrays
    paths: list[Path] = []
    name = run.scene
    if name in ("pinned-sphere", "ellipsoid-cell"):
        fig, ax = plt.subplots(2, 3, figsize=(14, 8.5))
        _reference_panel(ax[0, 0], res["reference"])
        ax[0, 0].set_title("remote reference k_nl(F)", fontsize=9)
        _inferred_panel(ax[0, 1], a, f"within factor 2: {res['within_factor_2']:.2f}; "
                                    f"regression exponent {res['regression_exponent']:.2f}")
        st, k = a["probe_sigma_true"], a["probe_k_lin"]
        ok = st > 0
        ax[0, 2].loglog(st[ok], k[ok] / res["k0"], "k.", ms=3)
        ax[0, 2].axhline(1.0, color="0.5", ls=":")
        ax[0, 2].set_xlabel("true local stress σ_true")
        ax[0, 2].set_ylabel("k_lin / k0")
        ax[0, 2].set_title(f"ρ(k_lin, σ) = {res['rho_klin_sigma']:.2f}", fontsize=9)
        _decay_panel(ax[1, 0], res, a)
        r = a["probe_r"]
        if name == "ellipsoid-cell":
            cls = a["probe_class"]
            for c, col in (("along", "C3"), ("perpendicular", "C1"), ("oblique", "0.7")):
                sel = cls == c
                ax[1, 1].loglog(r[sel], k[sel] / res["k0"], ".", color=col, ms=4, label=c)
            if "probe_k_lin_baseline" in a:
                ax[1, 1].loglog(r, a["probe_k_lin_baseline"] / res["k0"], "C0.", ms=3, alpha=0.6,
                                label="non-contracting cell")
            ax[1, 1].legend(fontsize=7)
            ax[1, 1].set_title("Fig. 3c: k_lin / k0 against distance", fontsize=9)
            # Fig. 3a/3d: the probe plane coloured by k_lin / k0 and by the inferred stress
            pos = a["probe_reference_positions"]
            axis = np.ones(3) / np.sqrt(3)
            perp = np.array([1.0, 1.0, -2.0]) / np.sqrt(6)
            u, v = pos @ axis, pos @ perp
            sc = ax[1, 2].scatter(u, v, c=np.log10(k / res["k0"]), cmap="Greens", s=12, edgecolors="none")
            fig.colorbar(sc, ax=ax[1, 2], label="log10 k_lin / k0")
            sn = a["probe_sigma_nsim"]
            out_ = ~np.isfinite(sn)
            ax[1, 2].scatter(u[out_], v[out_], marker="x", c="C3", s=10, label="outside NSIM")
            ax[1, 2].set_aspect("equal")
            ax[1, 2].legend(fontsize=7)
            ax[1, 2].set_title("Fig. 3a: probe plane (along the long axis, across)", fontsize=9)
        else:
            ax[1, 1].loglog(r, k / res["k0"], "k.", ms=3)
            ax[1, 1].set_xlabel("distance r")
            ax[1, 1].set_ylabel("k_lin / k0")
            ax[1, 1].set_title(f"SI Fig. 7f; ρ(k_lin, r) = {res['rho_klin_r']:.2f}", fontsize=9)
            okp = np.isfinite(a["probe_sigma_nsim"])
            ax[1, 2].loglog(r[ok], st[ok], "k.", ms=2, alpha=0.5, label="true σ")
            ax[1, 2].loglog(r[okp], a["probe_sigma_nsim"][okp], "C3.", ms=2, alpha=0.5, label="NSIM σ")
            ax[1, 2].set_xlabel("distance r")
            ax[1, 2].legend(fontsize=7)
            ax[1, 2].set_title("every probe (SI Fig. 7e before binning)", fontsize=9)
        fig.suptitle(f"{name}, preset {run.preset}: {res['params']['law']}", fontsize=10)
        paths.append(_save(fig, out / f"{name}.png"))
    elif name == "homogeneous-prestrain":
        fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
        _reference_panel(ax[0], res["reference"])
        _inferred_panel(ax[1], a, f"SI Fig. 6d: NSIM/true at large stress {res['proportionality_prefactor']:.2f}")
        paths.append(_save(fig, out / f"{name}.png"))
    elif name == "reference-curve":
        fig, ax = plt.subplots(figsize=(5.5, 4.2))
        _reference_panel(ax, res["reference"], (a["theory_force"], a["theory_k_nl"]))
        paths.append(_save(fig, out / f"{name}.png"))
    elif name == "macro-calibration":
        fig, ax = plt.subplots(figsize=(6, 4.5))
        for geo, col in (("isotropic", "C0"), ("uniaxial", "C2"), ("volume-conserving", "C3")):
            if f"{geo}_K" in a:
                k0 = res["geometries"][geo]["K0"]
                ax.loglog(a[f"{geo}_K_stress"], a[f"{geo}_K"] / k0, "-", color=col, label=geo)
        if "reference_k_nl" in a:
            ca = res.get("calibration_a", {}).get("isotropic")
            if ca:
                ax.loglog(ca * a["reference_forces"], a["reference_k_nl"] / a["reference_k0"][0], "k.",
                          label=f"micro k_nl/k0 at σ = a F (isotropic a = {ca:.3g})")
        ax.set_xlabel("scalar stress σ")
        ax.set_ylabel("K / K0")
        ax.legend(fontsize=7)
        ax.set_title("SI Fig. 8: macro calibration, three strain geometries", fontsize=9)
        paths.append(_save(fig, out / f"{name}.png"))
    return paths
