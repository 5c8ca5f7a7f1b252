"""MkDocs hook: LaTeX between $...$ / $$...$$ becomes MathML at build time (no JavaScript, no CDN).

Math is swapped for placeholders before Markdown runs (so ``_`` and ``*`` inside it are not
emphasis) and the MathML from :mod:`latex2mathml` is put back into the HTML afterwards.
Code spans and fenced code blocks are left alone. A formula latex2mathml cannot convert
is a warning, so ``mkdocs build --strict`` fails on it.
"""

from __future__ import annotations

import logging
import re

log = logging.getLogger("mkdocs.plugins.nsim_mathml")

_FENCE = re.compile(r"(^```.*?^```[ \t]*$)", re.S | re.M)
_CODE = re.compile(r"(`[^`\n]+`)")
_DISPLAY = re.compile(r"\$\$(.+?)\$\$", re.S)
_INLINE = re.compile(r"(?<![\\$\w])\$(?=\S)([^$\n]+?)(?<=\S)\$(?![\w$])")
_STASH: dict[str, dict[str, str]] = {}


def _convert(latex: str, display: bool, where: str) -> str:
    from latex2mathml.converter import convert
    try:
        return convert(latex.strip(), display="block" if display else "inline")
    except Exception as exc:  # latex2mathml raises many types
        log.warning(f"{where}: cannot convert the formula {latex.strip()[:80]!r} to MathML ({exc})")
        return f"<code>{latex}</code>"


def on_page_markdown(markdown: str, page, config, files):
    stash: dict[str, str] = {}
    where = page.file.src_uri

    def put(html: str, display: bool) -> str:
        key = f"NSIMMATH{len(stash)}X"
        stash[key] = f'<div class="math">{html}</div>' if display else html
        return f"\n\n{key}\n\n" if display else key

    def text_part(text: str) -> str:
        out = []
        for piece in _CODE.split(text):
            if piece.startswith("`") and piece.endswith("`") and len(piece) > 1:
                out.append(piece)
                continue
            piece = _DISPLAY.sub(lambda m: put(_convert(m.group(1), True, where), True), piece)
            piece = _INLINE.sub(lambda m: put(_convert(m.group(1), False, where), False), piece)
            out.append(piece)
        return "".join(out)

    parts = _FENCE.split(markdown)
    markdown = "".join(p if p.startswith("```") else text_part(p) for p in parts)
    _STASH[where] = stash
    return markdown


def on_page_content(html: str, page, config, files):
    stash = _STASH.pop(page.file.src_uri, {})
    for key, value in stash.items():
        html = html.replace(f"<p>{key}</p>", value).replace(key, value)
    return html
