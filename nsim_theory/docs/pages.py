"""All generated pages, writing them into docs/, and the staleness check."""

from __future__ import annotations

from pathlib import Path

from ..atomic import write_atomic

__all__ = ["generated_pages", "scene_pages", "scene_figures", "write_pages", "stale_pages", "HAND_PAGES"]

#: hand-kept pages of docs/ the home page links to (title, path)
HAND_PAGES = (("NSIM checked in 3D", "nsim3d.md"), ("The lattice: 3D spring networks", "lattice.md"),
              ("Inference on measured data", "inference.md"),
              ("The numeric F_eff evaluator", "numeric.md"), ("Reference data for other implementations",
                                                              "reference-data.md"),
              ("The disk caches: sharing and clearing", "caches.md"), ("Code layout: layers and contracts", "design.md"),
              ("Notes: run logs, cost studies, benchmarks", "notes/index.md"))

#: the figure of the home page (drawn by `nsim scene run ellipsoid-cell --preset paper --figures`)
HOME_FIGURE = "nsim3d_ellipsoid_paper.png"
#: the law and stresses of the home page's first example
HOME_LAW = ("exponential", {"mu": 50.0}, (1e-3, 1.0, 1e3))


def _law_example() -> list[str]:
    from .. import Law, effective_force
    from ..symbolic import strong_regime, weak_series
    name, params, sigmas = HOME_LAW
    law = Law(name, **params)
    feff = effective_force(law, list(sigmas))
    lead = weak_series(law, "1/2")[0]
    st = strong_regime(law)
    call = ", ".join([repr(name)] + [f"{k}={v:g}" for k, v in params.items()])
    return ["```python",
            "from nsim_theory import Law, effective_force",
            "from nsim_theory.symbolic import weak_series, strong_regime",
            "",
            f"law = Law({call})      # or Law(\"x + x**3/3\"), any sympy expression, Piecewise allowed",
            f"effective_force(law, {list(sigmas)})",
            f"# -> {', '.join(f'{v:.6g}' for v in feff)}",
            "weak_series(law, \"1/2\")[0]     # F_eff ~ coefficient * sigma**power at small stress",
            f"# -> power {lead.power}, coefficient {lead.coefficient}",
            "strong_regime(law).b          # F_eff / sigma at large stress",
            f"# -> {st.b}",
            "```"]


def _home(verdicts, scene_pages: dict[str, str]) -> str:
    counts = {k: sum(v.verdict == k for v in verdicts) for k in ("holds", "corrected", "fails", "undecided")}
    corrected = [v for v in verdicts if v.verdict in ("corrected", "fails")]
    scenes = list(scene_pages)
    lines = ["# nsim: Nonlinear Stress Inference Microscopy, checked", "",
             "**NSIM** reads the local stress in a fibre network (collagen, fibrin, Matrigel) from how stiff the "
             "network is where an optical tweezer pokes it: a stressed nonlinear network is stiffer, and a "
             "force-extension law f of its fibres maps the measured stiffness k_lin to an effective force "
             "F_eff and so to a stress σ = a F_eff (Eq. 1 of Han, Ronceray *et al.*, \"Cell contraction induces "
             "long-ranged stress stiffening in the extracellular matrix\"). `nsim` checks that theory "
             "symbolically (every numbered equation of SI §4 gets a computed verdict), numerically (F_eff for "
             "any law, fast and exact), in 3D (spring networks around a contracting cell, where the true "
             "stress is known, as in the paper's Fig. 3), and applies it to measured data.", "",
             f"![Fig. 3 recomputed: NSIM against the true stress around a contracting ellipsoidal cell]"
             f"({HOME_FIGURE})", "",
             "*Fig. 3 of the paper recomputed at its own size (`nsim scene run ellipsoid-cell --preset paper "
             "--figures`): the remote reference k_nl(F), inferred against true stress, k_lin against distance "
             "along and across the cell's axis, and the probe plane.*", "",
             "## Install", "",
             "```", "pip install .              # the library and the nsim command (Python 3.11 or newer)",
             "pip install \".[dask]\"       # + sweeps on a Dask cluster",
             "pip install \".[docs]\"       # + this site: nsim docs --out site (from the repository root)",
             "pip install \".[test]\"       # + the test suite", "```", "",
             "## What do you want to do?", "",
             "### Find F_eff for a force law, and what the paper says about it", "",
             *_law_example(), "",
             "`nsim verify` derives every equation of SI §4: " +
             ", ".join(f"**{n}** {k}" for k, n in counts.items()) + f" of {len(verdicts)} claims"
             + (f" (the corrected ones: {', '.join(f'[`{v.id}`](derivation/{_slug(v.id)}.md)' for v in corrected)})"
                if corrected else "") + ". Tutorial: [your own force law](generated/tutorials/t1_own_law.md); "
             "[the claims table](claims-table.md); [the derivation](derivation/index.md).", "",
             "### Turn tweezer data into a stress map", "",
             "```", "nsim infer --make-synthetic syn --law cubic       # traces, locations and bulk rheology "
             "with a known answer",
             "nsim infer --traces syn/traces --locations syn/locations.csv --macro syn/macro.csv --out res",
             "```", "",
             "`res/` holds σ at each location with a 95 % interval and a flag wherever NSIM does not apply. "
             "Tutorial: [tweezer traces to σ(r)](generated/tutorials/t3_tweezer_to_stress.md); "
             "[how to](howto/infer-stress.md); [the method](inference.md).", "",
             "### Run a 3D scene and read its verdict", "",
             "```", "nsim scene run pinned-sphere --preset quick --out run     # results JSON, .npz, ParaView .vtu",
             "nsim verify --scenes-only --preset quick --seeds 0        # the 3D claims judged on fresh runs",
             "```", "",
             "Tutorial: [a 3D scene](generated/tutorials/t4_scene.md); [how to](howto/run-a-scene.md)" +
             "".join(f"; [the 3D claims judged on stored records]({p})" for p in scenes) +
             "; [how the 3D check works](nsim3d.md).", "",
             "### Test your own implementation", "",
             "```", "nsim reference export ref            # reference values and their JSON Schema",
             "nsim reference check mine.json      # PASS/FAIL per case; exit 1 on a failure", "```", "",
             "and property tests with the public hypothesis strategies (`nsim_theory.strategies`). Tutorial: "
             "[property-test your implementation](generated/tutorials/t2_test_your_implementation.md); "
             "[how to](howto/test-your-implementation.md); [the reference data](reference-data.md).", "",
             "## The rest of the site", "",
             "- [Tutorials](generated/tutorials/index.md): scripts run when the site is built, with their outputs",
             "- [How-to guides](howto/check-a-law.md): one task each",
             "- Reference: [the command line](reference/cli.md), [the API](api/index.md), "
             "[the claims of SI §4](claims-table.md)" + "".join(f", [the 3D claims]({p})" for p in scenes) +
             ", [the catalog of laws](catalog.md)",
             "- Explanation: [the derivation of SI §4](derivation/index.md), a page per equation and per step"]
    lines += [f"- [{title}]({path})" for title, path in HAND_PAGES]
    return "\n".join(lines) + "\n"


def _slug(cid: str) -> str:
    from .derivation import claim_slug
    return claim_slug(cid)


def claims_table(verdicts) -> str:
    """Every claim with its verdict, evidence and correct form (the site's claims table)."""
    import sympy as sp

    from .derivation import claim_slug, md_text
    counts = {k: sum(v.verdict == k for v in verdicts) for k in ("holds", "corrected", "fails", "undecided")}
    lines = ["# The claims of SI §4 and main-text Eq. 1", "",
             "Computed by `nsim verify`: each verdict comes from a sympy derivation and an independent mpmath "
             "check. " + ", ".join(f"**{n}** {k}" for k, n in counts.items()) + f" of {len(verdicts)} claims.", "",
             "| claim | source | verdict | correct form | evidence |", "|---|---|---|---|---|"]
    for v in verdicts:
        form = ""
        if v.correct_form and v.verdict in ("corrected", "fails"):
            form = v.correct_form if "\\" in v.correct_form else sp.latex(sp.sympify(v.correct_form))
            form = f"${form}$"
        lines.append(f"| [`{v.id}`](derivation/{claim_slug(v.id)}.md) | {v.source} | **{v.verdict}** | {form} | "
                     f"{md_text(v.evidence)} |")
    return "\n".join(lines) + "\n"


def scene_pages(source: Path) -> dict[str, str]:
    """The pages the installed 3D-claim providers generate from the records under ``source``."""
    from ..cli import scene_verdict_providers
    pages: dict[str, str] = {}
    for provider in scene_verdict_providers():
        pages.update(provider.pages(source))
    return pages


def scene_figures(docs: Path) -> list[Path]:
    """The figures of those pages, drawn by the providers from the records under ``docs`` into ``docs``."""
    from ..cli import scene_verdict_providers
    return [path for provider in scene_verdict_providers() if hasattr(provider, "figures")
            for path in provider.figures(docs)]


def generated_pages(series_order: str = "5/2", verdicts=None, source: Path = Path("docs")) -> dict[str, str]:
    """Every generated page, by path relative to docs/ (Markdown text); the 3D verdicts' pages come
    from the records under ``source``."""
    from ..claims import verify
    from .api import api_pages
    from .catalog import catalog_page
    from .cli_reference import cli_page
    from .derivation import claim_pages, step_pages
    verdicts = verify() if verdicts is None else list(verdicts)
    scenes = scene_pages(source)
    pages = {"index.md": _home(verdicts, scenes), "catalog.md": catalog_page(),
             "claims-table.md": claims_table(verdicts), **scenes}
    pages.update(claim_pages(verdicts))
    pages.update(step_pages(verdicts, series_order))
    pages.update(api_pages())
    pages["reference/cli.md"] = cli_page()
    return {k: v if v.endswith("\n") else v + "\n" for k, v in pages.items()}


#: folders whose every page is generated (a page no longer generated is removed)
_GENERATED_FOLDERS = ("derivation", "api", "reference")


def write_pages(docs: Path, pages: dict[str, str]) -> list[Path]:
    """Write the pages under ``docs`` (atomically) and drop generated pages that no longer exist."""
    written = [write_atomic(docs / rel, text) for rel, text in pages.items()]
    for sub in _GENERATED_FOLDERS:
        for old in (docs / sub).glob("*.md"):
            if f"{sub}/{old.name}" not in pages:
                old.unlink()
    return written


def stale_pages(docs: Path, pages: dict[str, str]) -> list[str]:
    """Generated pages whose committed copy under ``docs`` differs (or is missing, or is extra)."""
    stale = [rel for rel, text in pages.items()
             if not (docs / rel).exists() or (docs / rel).read_text(encoding="utf-8") != text]
    for sub in _GENERATED_FOLDERS:
        stale += [f"{sub}/{p.name}" for p in sorted((docs / sub).glob("*.md")) if f"{sub}/{p.name}" not in pages]
    return stale
