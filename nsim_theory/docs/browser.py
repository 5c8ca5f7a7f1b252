"""The browser check: every page of a built site, loaded in headless Chromium, as a reader sees it.

:func:`check_site` serves the site on 127.0.0.1, opens each HTML page with Playwright driving
Debian's Chromium (``/usr/bin/chromium``; Playwright downloads no browser here), waits for KaTeX
and reports a :class:`Problem` for each of:

- raw Markdown in the visible text (``**``, ``](``, an unrendered ``$...$``, ``\\(`` or ``\\[``),
  outside code, preformatted text and typeset math;
- math left untypeset (an ``.arithmatex`` element without KaTeX output) or typeset as an error
  (``.katex-error``);
- a link to a page of the site that does not exist, or to an anchor that page does not have;
- an image that does not load (``naturalWidth`` 0) and any request of the page that fails;
- a page wider than the window (horizontal scrolling of the whole page).

:func:`screenshots` saves PNGs of chosen pages the same way.
"""

from __future__ import annotations

import contextlib
import functools
import http.server
import os
import shutil
import threading
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urldefrag, urljoin, urlparse

__all__ = ["Problem", "chromium", "check_site", "screenshots", "VIEWPORT"]

#: the window the pages are loaded in (CSS pixels)
VIEWPORT = {"width": 1280, "height": 900}

# what the page reports, in one evaluation: visible raw Markdown, math, images, links, width
_INSPECT = r"""() => {
  const skip = "code, pre, script, style, .katex, .arithmatex, .md-search, .md-source, .highlight, kbd";
  const raw = [];
  const walker = document.createTreeWalker(document.querySelector("article") || document.body, NodeFilter.SHOW_TEXT);
  const patterns = [[/\*\*/, "**"], [/\]\(/, "]("], [/\\\(|\\\[/, "\\( or \\["],
                    [/(^|[^\w$\\])\$[^$\s][^$]*[^$\s\\]\$(?![\w$])/, "$...$"]];
  while (walker.nextNode()) {
    const node = walker.currentNode;
    if (node.parentElement.closest(skip)) continue;
    for (const [re, what] of patterns) {
      if (re.test(node.textContent)) raw.push(what + ": " + node.textContent.trim().slice(0, 120));
    }
  }
  const untypeset = [...document.querySelectorAll(".arithmatex")]
    .filter(el => !el.querySelector(".katex, .katex-error")).map(el => el.textContent.trim().slice(0, 80));
  const errors = [...document.querySelectorAll(".katex-error")].map(el => el.getAttribute("title") || el.textContent);
  const images = [...document.images].filter(img => !(img.complete && img.naturalWidth > 0))
    .map(img => img.getAttribute("src"));
  const links = [...document.querySelectorAll("a[href]")].map(a => a.href);
  const ids = [...document.querySelectorAll("[id]")].map(el => el.id)
    .concat([...document.querySelectorAll("a[name]")].map(a => a.name));
  const doc = document.documentElement;
  return {raw, untypeset, errors, images, links, ids, width: doc.scrollWidth, window: window.innerWidth,
          typeset: doc.dataset.mathTypeset === "1" || !document.querySelector(".arithmatex")};
}"""


@dataclass(frozen=True)
class Problem:
    """One defect a reader would see on ``page`` (a path of the site): ``kind`` and what."""

    page: str
    kind: str
    detail: str

    def __str__(self) -> str:
        return f"{self.page}: {self.kind}: {self.detail}"


def chromium() -> str | None:
    """The Chromium executable to drive (``NSIM_CHROMIUM`` or Debian's), or None."""
    for cand in (os.environ.get("NSIM_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium")):
        if cand and Path(cand).is_file():
            return cand
    return None


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@contextlib.contextmanager
def _serve(site: Path):
    handler = functools.partial(_Quiet, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/"
    finally:
        server.shutdown()
        server.server_close()


@contextlib.contextmanager
def _browser():
    from playwright.sync_api import sync_playwright
    exe = chromium()
    if exe is None:
        raise FileNotFoundError("no Chromium found (apt-get install chromium, or set NSIM_CHROMIUM)")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=["--no-sandbox", "--disable-gpu"])
        try:
            yield browser
        finally:
            browser.close()


def _pages(site: Path) -> list[str]:
    skip = ("assets/", "search/")
    return sorted(p.relative_to(site).as_posix() for p in site.rglob("*.html")
                  if not p.relative_to(site).as_posix().startswith(skip) and p.name != "404.html")


def _load(page, url: str, failed: list[str]) -> dict:
    page.goto(url, wait_until="load")
    with contextlib.suppress(Exception):      # pages without math never set the flag
        page.wait_for_function("document.documentElement.dataset.mathTypeset === '1' || "
                               "!document.querySelector('.arithmatex')", timeout=5000)
    return page.evaluate(_INSPECT)


def check_site(site: Path, pages: list[str] | None = None) -> list[Problem]:
    """Load every HTML page of the built site ``site`` (or those listed) and return what is wrong."""
    site = Path(site).resolve()
    pages = _pages(site) if pages is None else pages
    problems: list[Problem] = []
    found: dict[str, dict] = {}
    with _serve(site) as base, _browser() as browser:
        page = browser.new_page(viewport=VIEWPORT)
        failed: list[str] = []
        page.on("requestfailed", lambda r: failed.append(f"{r.url} ({r.failure})"))
        page.on("response", lambda r: failed.append(f"{r.url} (HTTP {r.status})") if r.status >= 400 else None)
        for rel in pages:
            failed.clear()
            info = _load(page, base + rel, failed)
            found[rel] = info
            problems += [Problem(rel, "raw markdown", d) for d in info["raw"]]
            problems += [Problem(rel, "untypeset math", d) for d in info["untypeset"]]
            problems += [Problem(rel, "math error", d) for d in info["errors"]]
            problems += [Problem(rel, "image does not load", d) for d in info["images"]]
            problems += [Problem(rel, "request failed", d) for d in failed
                         if "/search/" not in d and "ERR_ABORTED" not in d]   # aborted: the next page began
            if info["width"] > info["window"]:
                problems.append(Problem(rel, "wider than the window", f"{info['width']} px > {info['window']} px"))
    problems += _link_problems(site, base, found)
    return problems


def _link_problems(site: Path, base: str, found: dict[str, dict]) -> list[Problem]:
    out: list[Problem] = []
    ids_of: dict[str, set[str]] = {rel: set(info["ids"]) for rel, info in found.items()}
    for rel, info in found.items():
        for href in dict.fromkeys(info["links"]):
            if not href.startswith(base):
                continue                       # another site: not ours to check offline
            target, frag = urldefrag(href)
            path = unquote(urlparse(target).path).lstrip("/") or "index.html"
            if path.endswith("/"):
                path += "index.html"
            if not (site / path).exists():
                out.append(Problem(rel, "broken link", href[len(base):]))
            elif frag and path.endswith(".html"):
                ids = ids_of.get(path)
                if ids is None:
                    ids = ids_of[path] = _ids_in_file(site / path)
                if unquote(frag) not in ids:
                    out.append(Problem(rel, "broken anchor", href[len(base):]))
    return out


def _ids_in_file(path: Path) -> set[str]:
    import re
    text = path.read_text(encoding="utf-8", errors="replace")
    return set(re.findall(r'\sid="([^"]+)"', text)) | set(re.findall(r'\sname="([^"]+)"', text))


def screenshots(site: Path, shots: dict[str, str], out: Path, *, full_page: bool = False) -> list[Path]:
    """Save a PNG of each page of ``shots`` (page path -> file name) under ``out``."""
    site, out = Path(site).resolve(), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    with _serve(site) as base, _browser() as browser:
        page = browser.new_page(viewport=VIEWPORT)
        for rel, name in shots.items():
            _load(page, urljoin(base, rel), [])
            page.screenshot(path=str(out / name), full_page=full_page)
            written.append(out / name)
    return written
