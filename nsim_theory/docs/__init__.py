"""The documentation site, built from the code: ``nsim docs --out DIR``.

Generated pages (:func:`generated_pages`) are Markdown computed from the library: one page
per claim of SI §4 with its verdict, evidence and checks from the claims registry and the
paper's printed form beside ours where they differ; one page per derivation step (the
maps of Eq. 16, their composition, the weak-regime series, the strong-regime argument,
the consequences for f) rendered as LaTeX from the sympy objects; the catalog of laws; the
API reference stubs. They are committed under ``docs/`` (``nsim docs --update``) so they
can be read in the repository, and a test (:func:`stale_pages`) fails when they no longer
match the code. :func:`build` stages ``docs/`` with fresh pages and figures and runs MkDocs
in strict mode (warnings are errors).
"""

from .pages import generated_pages, stale_pages, write_pages
from .site import build

__all__ = ["generated_pages", "write_pages", "stale_pages", "build"]
