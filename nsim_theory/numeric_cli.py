"""Face of the numeric side: ``nsim stability``, and the F_eff charts.

The benchmark is the ``feff`` suite of ``nsim bench`` (:mod:`nsim_theory.bench.feff`), which
draws its stability map and speed-vs-accuracy chart with :func:`plot_stability` and
:func:`plot_speed_accuracy` below.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from .atomic import write_atomic
from .catalog import CATALOG
from .errors import NsimError

__all__ = ["register_stability", "plot_stability", "plot_speed_accuracy", "TARGET_ERROR"]

TARGET_ERROR = 1e-12     # the accuracy target drawn on the charts
SERIES_RANGE = 1e-4      # the speed chart judges truncated series on sigma <= this
_DEFAULT_LAWS = [n for n in CATALOG if n != "linear"]


def _laws(names, domain: str | None = None):
    from .domain import parse_domain
    from .laws import Law
    if domain is not None and not names:
        raise NsimError("--domain applies to the laws given with --law; give at least one")
    dom = None if domain is None else parse_domain(domain)
    out = []
    for n in names or _DEFAULT_LAWS:
        try:
            out.append(Law(n, domain=dom))
        except NsimError as exc:
            raise NsimError(f"--law {n!r}: {exc}") from None
    return out


# ---------------------------------------------------------------------------- figures
_STYLE = {"auto": ("k", "-", 2.2), "root (float64)": ("tab:blue", "-", 1.4),
          "root (naive float64)": ("tab:red", "--", 1.2), "closed (stable)": ("tab:green", "-", 1.2),
          "closed (sympy.solve)": ("tab:olive", ":", 1.6)}


def _style(name: str, i: int):
    if name in _STYLE:
        return _STYLE[name]
    if name.startswith("series"):
        return (f"C{4 + i % 4}", "-.", 1.0)
    return ("tab:purple" if "15" in name else "tab:pink", ":", 1.4)


def plot_stability(maps, path: Path) -> None:
    """One panel per law: relative error of every method against sigma."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = len(maps)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.8 * rows), squeeze=False)
    floor = 1e-17
    for ax, m in zip(axes.flat, maps):
        for i, (name, r) in enumerate(m.methods.items()):
            if not np.isfinite(r.rel_error).any():
                continue
            c, ls, lw = _style(name, i)
            e = np.clip(np.where(np.isfinite(r.rel_error), r.rel_error, np.nan), floor, 1e3)
            ax.plot(m.sigma, e, color=c, ls=ls, lw=lw, label=name)
            bad = (r.failure >= 2) & (r.failure <= 4)
            if bad.any():
                ax.plot(m.sigma[bad], np.full(bad.sum(), 1e3), "x", color=c, ms=5)
        ax.axhline(m.tol, color="0.4", lw=0.8)
        ax.set(xscale="log", yscale="log", ylim=(floor / 2, 3e3), title=m.law_name,
               xlabel="stress σ", ylabel="relative error of F_eff")
        ax.text(m.sigma[0], m.tol * 3, f"tol {m.tol:g}", fontsize=7, color="0.4")
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    seen: dict = {}
    for ax in axes.flat[:n]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), loc="lower center", ncol=6, fontsize=8, frameon=False)
    fig.suptitle(f"Stability map of F_eff (reference: {maps[0].reference_digits}-digit mpmath); "
                 "× = overflow / no convergence / out of domain, plotted at the top", fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.96))
    _save(fig, path)


def plot_speed_accuracy(maps, path: Path) -> None:
    """Time per evaluation against the worst error over the grid, every method and law."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    markers = "os^vD<>ph*PXd8"
    names = list(dict.fromkeys(k for m in maps for k in m.methods))
    labelled = set()
    for j, m in enumerate(maps):
        for i, name in enumerate(names):
            r = m.methods.get(name)
            if r is None or not np.isfinite(r.seconds_per_point):
                continue
            e = r.rel_error
            if name.startswith("series"):     # a local method: judged where it is meant to be used
                e = e[m.sigma <= SERIES_RANGE]
            e = e[np.isfinite(e)]
            if not e.size:
                continue
            ax.plot(r.seconds_per_point, min(max(float(e.max()), 1e-17), 1e2), markers[i % len(markers)],
                    color=f"C{j}", ms=7, alpha=0.85, label=None if name in labelled else name)
            labelled.add(name)
    for j, m in enumerate(maps):
        ax.plot([], [], "s", color=f"C{j}", label=m.law_name)
    ax.axhline(TARGET_ERROR, color="0.4", lw=0.8)
    ax.axvline(1 / 2e6, color="0.6", lw=0.8, ls="--")
    ax.axvline(1 / 2e7, color="0.6", lw=0.8, ls=":")
    ax.axhspan(1.0, 3e2, color="0.92", zorder=0)
    ax.text(1.1e-8, 3.0, "no digits left (error clipped at 1e2)", fontsize=7, color="0.35")
    ax.set(xscale="log", yscale="log", xlabel="seconds per stress (one core, 20,000 stresses per call)",
           ylabel=f"max relative error, σ ∈ [1e-12, 1e8] (series: σ ≤ {SERIES_RANGE:g})",
           title="Speed vs accuracy of F_eff methods (targets: 1e-12; 2e6/s and 2e7/s)")
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    fig.tight_layout()
    _save(fig, path)


def _save(fig, path: Path) -> None:
    import io
    import matplotlib.pyplot as plt
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    write_atomic(path, buf.getvalue())


# ---------------------------------------------------------------------------- stability
def register_stability(subparsers) -> None:
    p = subparsers.add_parser("stability", help="where each F_eff method can be trusted (error vs 50-digit mpmath)",
                              description="Relative error of every F_eff method against a high-precision "
                                          "reference over sigma, and where each fails.")
    p.add_argument("--law", action="append", help="catalog name or expression (repeatable; default: catalog)")
    p.add_argument("--domain", metavar="LO,HI", help="domain of every --law (inf allowed, e.g. -inf,1); "
                                                      "default: each law's natural domain")
    p.add_argument("--points", type=int, default=61, help="grid points from 1e-12 to 1e8 (default 61)")
    p.add_argument("--digits", type=int, default=50, help="reference digits (default 50)")
    p.add_argument("--tol", type=float, default=1e-12, help="relative error that counts as trusted")
    p.add_argument("--figure", type=Path, help="also write the stability map PNG here")
    p.add_argument("--json", action="store_true", help="print the full map as JSON")
    p.set_defaults(handler=_stability)


def _compute_maps(laws, points: int, digits: int, tol: float, desc: str):
    from tqdm import tqdm
    from .stability import stability_map
    maps = []
    sigma = np.logspace(-12, 8, points)
    with tqdm(total=len(laws), desc=desc, file=sys.stderr, leave=False) as bar:
        for law in laws:
            bar.set_postfix_str(law.name)
            maps.append(stability_map(law, sigma=sigma, reference_digits=digits, tol=tol,
                                      progress=lambda name: bar.set_postfix_str(f"{law.name}: {name}")))
            bar.update()
    return maps


def _stability(args) -> int:
    from .cli import dump_json
    if args.points < 3 or args.digits < 20 or not args.tol > 0:
        raise NsimError("--points must be >= 3, --digits >= 20 and --tol > 0")
    maps = _compute_maps(_laws(args.law, args.domain), args.points, args.digits, args.tol, "stability")
    if args.figure:
        plot_stability(maps, args.figure)
    if args.json:
        dump_json([m.as_dict() for m in maps])
        return 0
    for m in maps:
        print(f"{m.law_name}  (tol {m.tol:g}, reference {m.reference_digits} digits)")
        for name, r in m.methods.items():
            trusted = ", ".join(f"[{a:.2g}, {b:.2g}]" for a, b in r.trusted) or "nowhere"
            extra = f"  ({r.note})" if r.note else ""
            print(f"  {name:22s} max err {r.max_error:9.2e}  {r.seconds_per_point:9.2e} s/pt  trusted {trusted}{extra}")
    return 0
