"""All generated pages, writing them into docs/, and the staleness check."""

from __future__ import annotations

from pathlib import Path

from ..atomic import write_atomic

__all__ = ["generated_pages", "write_pages", "stale_pages", "HAND_PAGES"]

#: hand-kept pages of docs/ the home page links to (title, path)
HAND_PAGES = (("The lattice: 3D spring networks", "lattice.md"), ("Inference on measured data", "inference.md"),
              ("The numeric F_eff evaluator", "numeric.md"), ("Reference data for other implementations",
                                                              "reference-data.md"),
              ("Benchmarks", "benchmarks/index.md"), ("The disk caches: sharing and clearing", "caches.md"),
              ("Code layout: layers and contracts", "design.md"))


def _home(verdicts) -> str:
    counts = {k: sum(v.verdict == k for v in verdicts) for k in ("holds", "corrected", "fails", "undecided")}
    lines = ["# nsim: Nonlinear Stress Inference Microscopy, checked", "",
             "This site is built from the code by `nsim docs --out DIR`; the derivation, the catalog and the API "
             "reference are generated, so they show what the library computes.", "",
             "Claims of SI §4 and main-text Eq. 1: " + ", ".join(f"**{n}** {k}" for k, n in counts.items()) +
             f" of {len(verdicts)}.", "",
             "- [The derivation of SI §4](derivation/index.md): a page per equation with its verdict, a page per step",
             "- [The claims table](claims-table.md): every verdict with its evidence and correct form",
             "- [The catalog of laws](catalog.md): F_eff curves, regimes, stability maps",
             "- [API reference](api/index.md)"]
    lines += [f"- [{title}]({path})" for title, path in HAND_PAGES]
    return "\n".join(lines) + "\n"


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


def generated_pages(series_order: str = "5/2", verdicts=None) -> dict[str, str]:
    """Every generated page, by path relative to docs/ (Markdown text)."""
    from ..claims import verify
    from .api import api_pages
    from .catalog import catalog_page
    from .derivation import claim_pages, step_pages
    verdicts = verify() if verdicts is None else list(verdicts)
    pages = {"index.md": _home(verdicts), "catalog.md": catalog_page(), "claims-table.md": claims_table(verdicts)}
    pages.update(claim_pages(verdicts))
    pages.update(step_pages(verdicts, series_order))
    pages.update(api_pages())
    return {k: v if v.endswith("\n") else v + "\n" for k, v in pages.items()}


def write_pages(docs: Path, pages: dict[str, str]) -> list[Path]:
    """Write the pages under ``docs`` (atomically) and drop generated pages that no longer exist."""
    written = [write_atomic(docs / rel, text) for rel, text in pages.items()]
    for sub in ("derivation", "api"):
        for old in (docs / sub).glob("*.md"):
            if f"{sub}/{old.name}" not in pages:
                old.unlink()
    return written


def stale_pages(docs: Path, pages: dict[str, str]) -> list[str]:
    """Generated pages whose committed copy under ``docs`` differs (or is missing, or is extra)."""
    stale = [rel for rel, text in pages.items()
             if not (docs / rel).exists() or (docs / rel).read_text(encoding="utf-8") != text]
    for sub in ("derivation", "api"):
        stale += [f"{sub}/{p.name}" for p in sorted((docs / sub).glob("*.md")) if f"{sub}/{p.name}" not in pages]
    return stale
