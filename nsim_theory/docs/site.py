"""Stage docs/ with fresh generated pages and figures, then run MkDocs in strict mode.

Why MkDocs: the hand-kept docs are Markdown already and are used as they are; ``--strict``
turns every warning (broken link, unconvertible formula, bad docstring) into an error; the
API reference comes from the numpy-style docstrings through mkdocstrings; math becomes
MathML at build time (:mod:`nsim_theory.docs.mathml_hook`), so the site needs no
JavaScript and nothing from the network.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from pathlib import Path

import yaml

from ..errors import NsimError
from .derivation import STEPS

__all__ = ["build", "config"]

_HERE = Path(__file__).resolve().parent


def config(docs_dir: Path, site_dir: Path) -> dict:
    """The MkDocs configuration of the site."""
    return {
        "site_name": "nsim",
        "site_description": "Nonlinear Stress Inference Microscopy, checked symbolically, numerically and in 3D",
        "docs_dir": str(docs_dir), "site_dir": str(site_dir), "use_directory_urls": False,
        "theme": {"name": "mkdocs"},
        "nav": [{"Home": "index.md"},
                {"Derivation of SI §4": ["derivation/index.md"] + [f"derivation/step-{k}.md" for k in STEPS]},
                {"Claims": "claims-table.md"}, {"Catalog": "catalog.md"},
                {"Lattice (3D)": "lattice.md"}, {"NSIM in 3D": "nsim3d.md"}, {"Inference": "inference.md"}, {"Numeric F_eff": "numeric.md"},
                {"Reference data": "reference-data.md"}, {"Disk caches": "caches.md"}, {"Code layout": "design.md"},
                {"Benchmarks": ["benchmarks/index.md",
                                {"Beyond the paper's size (R = 40, 55)": "benchmarks/lattice-large.md"}]},
                {"API": "api/index.md"}],
        "hooks": [str(_HERE / "mathml_hook.py")],
        "markdown_extensions": ["tables", "toc", "admonition", "pymdownx.superfences"],
        "plugins": [{"mkdocstrings": {"handlers": {"python": {
            "paths": [str(_HERE.parent.parent)],
            "options": {"docstring_style": "numpy", "show_source": False, "show_root_heading": False,
                        "members_order": "source", "filters": ["!^_"], "show_if_no_docstring": False,
                        "heading_level": 2}}}}}],
        "validation": {"nav": {"omitted_files": "info"},
                       "links": {"not_found": "warn", "absolute_links": "info", "unrecognized_links": "warn"}},
        # claims.md is `nsim verify --markdown`'s plain document; the site shows claims-table.md instead
        "exclude_docs": "claims.md\n",
    }


class _Collect(logging.Handler):
    def __init__(self):
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record):
        self.messages.append(record.getMessage())


def build(out: Path, *, source: Path = Path("docs"), series_order: str = "5/2", strict: bool = True,
          pages: dict[str, str] | None = None, figures: bool = True) -> dict:
    """Build the site into ``out`` from ``source`` plus freshly generated pages; returns a summary.

    Raises NsimError with the warnings when ``strict`` and MkDocs warned.
    """
    from mkdocs.commands.build import build as mkdocs_build
    from mkdocs.config import load_config

    from .catalog import catalog_figures
    from .pages import generated_pages, write_pages
    if not source.is_dir():
        raise NsimError(f"docs source {source} is not a folder (run from the repository root or pass --source)")
    pages = generated_pages(series_order) if pages is None else pages
    with tempfile.TemporaryDirectory(prefix="nsim-docs-") as tmp:
        stage = Path(tmp) / "docs"
        shutil.copytree(source, stage, ignore=shutil.ignore_patterns("__pycache__", ".*"))
        write_pages(stage, pages)
        if figures:
            figs = catalog_figures(stage)
        else:   # a faster build: the catalog page without its figures
            figs = []
            text = (stage / "catalog.md").read_text(encoding="utf-8")
            (stage / "catalog.md").write_text("\n".join(l for l in text.splitlines() if not l.startswith("![")),
                                              encoding="utf-8")
        cfg_path = Path(tmp) / "mkdocs.yml"
        cfg_path.write_text(yaml.safe_dump(config(stage, out.resolve())), encoding="utf-8")
        cfg = load_config(str(cfg_path), strict=strict)
        collect = _Collect()
        logger = logging.getLogger("mkdocs")
        logger.addHandler(collect)
        try:
            mkdocs_build(cfg)
        except Exception as exc:  # mkdocs aborts strict builds with its own exception type
            if not collect.messages:
                raise NsimError(f"mkdocs build failed: {exc}") from None
        finally:
            logger.removeHandler(collect)
        if strict and collect.messages:
            raise NsimError(f"mkdocs warned {len(collect.messages)} time(s) (strict): " + " | ".join(collect.messages[:8]))
    return {"out": str(out), "pages": len(pages), "figures": len(figs), "warnings": collect.messages}
