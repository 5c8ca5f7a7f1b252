"""Stage docs/ with fresh generated pages and figures, then run MkDocs in strict mode.

The site uses the Material theme with its sections as tabs: tutorials (scripts under
``docs/tutorials/`` run at build time by mkdocs-gallery, so their outputs and figures are
made by running them), how-to guides, reference (CLI, API, claims, catalog), explanation
(the derivation, the 3D check) and notes (dated measurement logs, benchmarks). Math is
written ``$...$`` / ``$$...$$``; ``pymdownx.arithmatex`` keeps it away from Markdown and KaTeX
typesets it in the browser (:mod:`nsim_theory.docs.math`). ``--strict`` turns every MkDocs
warning (a broken link, a bad docstring, a tutorial that raises) into an error.
"""

from __future__ import annotations

import contextlib
import logging
import shutil
import tempfile
from pathlib import Path

import yaml

from ..errors import NsimError
from .derivation import STEPS

__all__ = ["build", "config", "nav", "TUTORIALS_SOURCE", "TUTORIALS_OUT"]

_ROOT = Path(__file__).resolve().parent.parent.parent
#: tutorial scripts (mkdocs-gallery sources) under docs/, and where their pages are generated
TUTORIALS_SOURCE = "tutorials"
TUTORIALS_OUT = "generated/tutorials"

#: the hand-kept pages by section (title, path relative to docs/); the generated ones are added in nav()
HOWTO = [("Check a force law", "howto/check-a-law.md"),
         ("Stress maps from tweezer data", "howto/infer-stress.md"),
         ("Run a 3D scene and read its verdicts", "howto/run-a-scene.md"),
         ("Test your own implementation", "howto/test-your-implementation.md"),
         ("Sweep seeds on Dask or processes", "howto/sweep.md"),
         ("Build these docs", "howto/build-the-docs.md")]
EXPLANATION = [("NSIM checked in 3D", "nsim3d.md"), ("The lattice: 3D spring networks", "lattice.md"),
               ("Inference on measured data", "inference.md"), ("The numeric F_eff evaluator", "numeric.md"),
               ("The strong regime: when F_eff is proportional to σ", "strong_regime.md"),
               ("Code layout: layers and contracts", "design.md")]
NOTES = [("About these notes", "notes/index.md"), ("NSIM in 3D: runs and cost studies", "notes/nsim3d-runs.md"),
         ("The lattice: runs and cost studies", "notes/lattice-runs.md"), ("Benchmarks", "benchmarks/index.md"),
         ("Beyond the paper's size (R = 40, 55)", "benchmarks/lattice-large.md"),
         ("The lattice Green's function and the exterior boundary", "notes/green.md"),
         ("Is the remote reference remote? (finite size)", "notes/finite-size.md"),
         ("Mutation testing: planted bugs the tests catch", "mutation.md"),
         ("Screenshots of the site", "notes/screenshots.md")]


def nav(scene_pages=("verdicts-3d.md",)) -> list:
    """The site's navigation: tutorials, how-to guides, reference, explanation, notes."""
    pairs = lambda items: [{title: path} for title, path in items]  # noqa: E731
    return [{"Home": "index.md"},
            {"Tutorials": [f"{TUTORIALS_OUT}/index.md"]},
            {"How-to guides": pairs(HOWTO)},
            {"Reference": [{"Command line": "reference/cli.md"}, {"API": "api/index.md"},
                           {"Claims of SI §4": "claims-table.md"},
                           *({"3D claims (Fig. 3, SI §2-3)": p} for p in scene_pages),
                           {"Catalog of laws": "catalog.md"}, {"Reference data": "reference-data.md"},
                           {"Disk caches": "caches.md"}]},
            {"Explanation": [{"Derivation of SI §4": ["derivation/index.md"] +
                              [f"derivation/step-{k}.md" for k in STEPS]}] + pairs(EXPLANATION)},
            {"Notes": pairs(NOTES)}]


def config(docs_dir: Path, site_dir: Path, *, run_tutorials: bool = True, katex: str = "assets/katex",
           scene_pages=("verdicts-3d.md",)) -> dict:
    """The MkDocs configuration of the site; ``katex`` is where katex.min.js/.css are (a folder
    of the site or a URL)."""
    from .math import extra_css, extra_javascript
    return {
        "site_name": "nsim",
        "site_description": "Nonlinear Stress Inference Microscopy, checked symbolically, numerically and in 3D",
        "docs_dir": str(docs_dir), "site_dir": str(site_dir), "use_directory_urls": False,
        "theme": {"name": "material", "font": False,      # no web fonts: the site needs nothing from the network
                  "features": ["navigation.tabs", "navigation.sections", "navigation.top", "content.code.copy"]},
        "nav": nav(scene_pages),
        "hooks": [str(Path(__file__).resolve().parent / "gallery_hook.py")],
        "extra_css": extra_css(katex), "extra_javascript": extra_javascript(katex),
        "markdown_extensions": ["tables", "toc", "admonition", "attr_list", "md_in_html",
                                {"pymdownx.arithmatex": {"generic": True}}, "pymdownx.superfences"],
        "plugins": [
            "search",
            {"gallery": {"examples_dirs": [f"{docs_dir.name}/{TUTORIALS_SOURCE}"],    # relative to mkdocs.yml
                         "gallery_dirs": [f"{docs_dir.name}/{TUTORIALS_OUT}"],
                         "filename_pattern": r"/t\d", "within_subsection_order": "FileNameSortKey",
                         "plot_gallery": run_tutorials, "abort_on_example_error": True,
                         "download_all_examples": False, "show_memory": False}},
            {"mkdocstrings": {"handlers": {"python": {
                "paths": [str(_ROOT)],
                "options": {"docstring_style": "numpy", "show_source": False, "show_root_heading": False,
                            "members_order": "source", "filters": ["!^_"], "show_if_no_docstring": False,
                            "heading_level": 2}}}}}],
        "validation": {"nav": {"omitted_files": "info"},
                       "links": {"not_found": "warn", "absolute_links": "info", "unrecognized_links": "warn",
                                 "anchors": "warn"}},
        # claims.md is `nsim verify --markdown`'s plain document (the site shows claims-table.md instead);
        # the records are read when the site is built, not published
        "exclude_docs": "claims.md\nrecords/\n",
    }


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def _drop_figures(stage: Path) -> None:
    """The catalog page without its figures (a faster build)."""
    text = (stage / "catalog.md").read_text(encoding="utf-8")
    (stage / "catalog.md").write_text("\n".join(l for l in text.splitlines() if not l.startswith("![")) + "\n",
                                      encoding="utf-8")


def build(out: Path, *, source: Path = Path("docs"), series_order: str = "5/2", strict: bool = True,
          pages: dict[str, str] | None = None, figures: bool = True, tutorials: bool | None = None) -> dict:
    """Build the site into ``out`` from ``source`` plus freshly generated pages; returns a summary.

    ``figures`` draws the catalog figures; ``tutorials`` (default: as ``figures``) runs the tutorial
    scripts, whose pages otherwise show their code without outputs. Raises NsimError with the
    warnings when ``strict`` and MkDocs warned.
    """
    from mkdocs.commands.build import build as mkdocs_build
    from mkdocs.config import load_config

    from .catalog import catalog_figures
    from .math import stage_katex
    from .pages import generated_pages, scene_figures, write_pages
    if not source.is_dir():
        raise NsimError(f"docs source {source} is not a folder (run from the repository root or pass --source)")
    source = source.resolve()
    tutorials = figures if tutorials is None else tutorials
    pages = generated_pages(series_order, source=source) if pages is None else pages
    out = out.resolve()
    with tempfile.TemporaryDirectory(prefix="nsim-docs-") as tmp:
        stage = Path(tmp) / "docs"
        shutil.copytree(source, stage, ignore=shutil.ignore_patterns("__pycache__", ".*"))
        write_pages(stage, pages)
        figs = scene_figures(stage)                 # the 3D verdicts' figures, from docs/records
        figs += catalog_figures(stage) if figures else []
        if not figures:
            _drop_figures(stage)
        katex = stage_katex(stage)
        scenes = tuple(p for p in pages if p.startswith("verdicts-"))
        cfg_path = Path(tmp) / "mkdocs.yml"
        cfg_path.write_text(yaml.safe_dump(config(stage, out, run_tutorials=tutorials, katex=katex,
                                                  scene_pages=scenes)), encoding="utf-8")
        collect = _Collect()
        logger = logging.getLogger("mkdocs")
        logger.addHandler(collect)
        try:
            with contextlib.chdir(tmp):       # mkdocs-gallery runs from the folder of mkdocs.yml
                cfg = load_config(str(cfg_path), strict=strict)
                mkdocs_build(cfg)
        except Exception as exc:  # mkdocs aborts strict builds with its own exception type
            if not collect.messages:
                raise NsimError(f"mkdocs build failed: {exc}") from None
        finally:
            logger.removeHandler(collect)
        if strict and collect.messages:
            raise NsimError(f"mkdocs warned {len(collect.messages)} time(s) (strict): " + " | ".join(collect.messages[:8]))
    return {"out": str(out), "pages": len(pages), "figures": len(figs), "tutorials_run": tutorials,
            "katex": katex, "warnings": collect.messages}
