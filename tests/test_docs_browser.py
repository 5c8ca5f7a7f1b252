"""The built site in headless Chromium: every page reads clean, and the check catches each defect.

One build (tutorials run, catalog figures skipped) serves every test of this module. Selected
with ``-m browser``; needs Playwright and Debian's Chromium (``.ci/run`` installs both), and is
skipped without them except in CI, where it fails.
"""

import os
import re
import shutil
from pathlib import Path

import pytest

from nsim_theory.docs import build, generated_pages

DOCS = Path(__file__).resolve().parent.parent / "docs"
pytestmark = [pytest.mark.slow, pytest.mark.browser]


def _browser_or_skip():
    from nsim_theory.docs.browser import chromium
    missing = []
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing.append("playwright (pip install playwright)")
    if chromium() is None:
        missing.append("Chromium (apt-get install chromium)")
    if missing:
        if os.environ.get("CI"):
            pytest.fail("the browser check needs " + " and ".join(missing))
        pytest.skip("needs " + " and ".join(missing))


@pytest.fixture(scope="module")
def site(all_verdicts, tmp_path_factory):
    _browser_or_skip()
    out = tmp_path_factory.mktemp("browser") / "site"
    pages = generated_pages(verdicts=list(all_verdicts), source=DOCS)
    summary = build(out, source=DOCS, pages=pages, figures=False, tutorials=True)
    assert summary["warnings"] == [] and summary["katex"] == "assets/katex", summary
    return out


def test_every_page_reads_clean_in_chromium(site):
    from nsim_theory.docs.browser import check_site
    problems = check_site(site)
    assert problems == [], "\n".join(map(str, problems[:40]))


def _text(html: str) -> str:
    import html as h
    return h.unescape(re.sub(r"<[^>]+>", "", html))


def test_the_tutorials_ran_and_their_figures_are_on_the_pages(site):
    tutorials = site / "generated" / "tutorials"
    t1 = _text((tutorials / "t1_own_law.html").read_text())
    assert "F_eff/sigma = 1.41378" in t1 and "b = sqrt(2) = 1.414214" in t1       # printed by the script
    for name in ("t1_own_law", "t3_tweezer_to_stress", "t4_scene"):
        html = (tutorials / f"{name}.html").read_text()
        images = re.findall(r'<img[^>]+src="(images/mkd_glr_[^"]+\.png)"', html)
        assert images, name
        assert all((tutorials / src).stat().st_size > 1000 for src in images)
    assert "exit status 1" in _text((tutorials / "t2_test_your_implementation.html").read_text())
    assert "covered: True" in _text((tutorials / "t3_tweezer_to_stress.html").read_text())
    assert "seed 1: computed, success True" in _text((tutorials / "t5_sweep.html").read_text())


#: each defect, planted in a copy of a clean page: (the text it replaces, the planted text)
PLANTS = {
    "raw markdown": ("<article", "<article><p>a planted **bold** artefact</p"),
    "untypeset math": ('src="../assets/katex-init.js"', 'src="../assets/none.js"'),
    "broken link": ("<article", '<article><a href="nowhere.html">x</a'),
    "broken anchor": ("<article", '<article><a href="si-eq23.html#no-such-section">x</a'),
    "image does not load": ("<article", '<article><img src="missing.png" alt="x"'),
    "wider than the window": ("<article", '<article><div style="width: 3000px">wide</div'),
}


def test_the_check_fails_on_each_planted_defect(site, tmp_path):
    from nsim_theory.docs.browser import check_site
    planted = tmp_path / "site"
    shutil.copytree(site, planted)
    clean = (planted / "derivation" / "si-eq23.html").read_text()
    pages = {}
    for kind, (old, new) in PLANTS.items():
        assert old in clean
        rel = f"derivation/planted-{kind.replace(' ', '-')}.html"
        (planted / rel).write_text(clean.replace(old, new, 1))
        pages[rel] = kind
    problems = check_site(planted, pages=["derivation/si-eq23.html", *pages])
    assert [p for p in problems if p.page == "derivation/si-eq23.html"] == []
    for rel, kind in pages.items():
        assert kind in {p.kind for p in problems if p.page == rel}, (kind, problems)
