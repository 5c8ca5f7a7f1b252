"""The documentation site, built from the code: ``nsim docs --out DIR``.

Generated pages (:func:`generated_pages`) are Markdown computed from the library: the home
page (what NSIM is, install, one example per kind of user, with the F_eff example computed);
one page per claim of SI §4 with its verdict, evidence and checks from the claims registry
and the paper's printed form beside ours where they differ; one page per derivation step
rendered as LaTeX from the sympy objects; the claims table; the 3D verdicts from the records
under ``docs/records`` (the ``nsim.scene_verdicts`` providers); the catalog of laws; every
``nsim`` subcommand's help (:mod:`.cli_reference`); the API reference stubs. They are committed
under ``docs/`` (``nsim docs --update``) so they can be read in the repository, and a test
(:func:`stale_pages`) fails when they no longer match the code. :func:`build` stages ``docs/``
with fresh pages, figures and the tutorials run, and runs MkDocs in strict mode (warnings are
errors); :mod:`.browser` loads the built site in headless Chromium.
"""

from .pages import generated_pages, stale_pages, write_pages
from .site import build

__all__ = ["generated_pages", "write_pages", "stale_pages", "build"]
