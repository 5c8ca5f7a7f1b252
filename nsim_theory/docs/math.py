"""Math on the site: ``pymdownx.arithmatex`` wraps each formula, KaTeX typesets it in the browser.

Arithmatex (generic mode) turns ``$...$`` into ``<span class="arithmatex">\\(...\\)</span>`` and
``$$...$$`` into a ``<div class="arithmatex">\\[...\\]</div>``, so ``*`` and ``_`` inside a formula
are never Markdown emphasis. ``docs/assets/katex-init.js`` typesets every such element with KaTeX
(an error shows as a ``.katex-error`` span, which the browser check reports) and
``docs/assets/nsim.css`` lets long display formulas scroll inside their box instead of widening
the page. KaTeX itself is copied into the site from Debian's ``libjs-katex`` (or the folder named
by ``NSIM_DOCS_KATEX``) when it is installed, so the site needs nothing from the network; otherwise
the pages load it from a CDN.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

__all__ = ["KATEX_CDN", "katex_source", "stage_katex", "extra_css", "extra_javascript"]

#: KaTeX from a CDN, used only when no local copy is installed
KATEX_CDN = "https://cdn.jsdelivr.net/npm/katex@0.16.11/dist"
_DEBIAN = Path("/usr/share/javascript/katex")


def katex_source() -> Path | None:
    """The installed KaTeX folder (katex.min.js, katex.min.css, fonts/), or None."""
    for cand in (os.environ.get("NSIM_DOCS_KATEX"), _DEBIAN):
        if cand and (Path(cand) / "katex.min.js").is_file() and (Path(cand) / "katex.min.css").is_file():
            return Path(cand)
    return None


def stage_katex(stage: Path) -> str:
    """Copy the installed KaTeX under ``stage/assets/katex`` and return that path, or return the CDN."""
    src = katex_source()
    if src is None:
        return KATEX_CDN
    dest = stage / "assets" / "katex"
    dest.mkdir(parents=True, exist_ok=True)
    for name in ("katex.min.js", "katex.min.css"):
        shutil.copyfile(src / name, dest / name)
    fonts = (src / "fonts").resolve()
    if fonts.is_dir():     # Debian's fonts/ is a link to the fonts-katex package
        shutil.copytree(fonts, dest / "fonts", ignore=shutil.ignore_patterns("*.ttf", "*.woff"),
                        dirs_exist_ok=True)
    return "assets/katex"


def extra_css(katex: str) -> list[str]:
    return [f"{katex}/katex.min.css", "assets/nsim.css"]


def extra_javascript(katex: str) -> list[str]:
    return [f"{katex}/katex.min.js", "assets/katex-init.js"]
