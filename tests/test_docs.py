"""The docs site: generated pages are fresh, every SI §4 equation has a page, the strict build passes."""

import re
import shutil
from pathlib import Path

import pytest

from nsim_theory.cli import main
from nsim_theory.docs import build, generated_pages, stale_pages
from nsim_theory.docs.derivation import claim_slug

DOCS = Path(__file__).resolve().parent.parent / "docs"
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def verdicts(all_verdicts):
    return list(all_verdicts)


@pytest.fixture(scope="module")
def pages(verdicts):
    return generated_pages(verdicts=verdicts, source=DOCS)


def test_the_committed_generated_pages_are_not_stale(pages):
    stale = stale_pages(DOCS, pages)
    assert not stale, f"stale generated pages {stale}: run `nsim docs --update`"


def test_a_changed_page_is_reported_stale(pages, tmp_path):
    docs = tmp_path / "docs"
    shutil.copytree(DOCS, docs)
    assert stale_pages(docs, pages) == []
    page = docs / "derivation" / "si-eq23.md"
    page.write_text(page.read_text().replace("Verdict: corrected", "Verdict: holds"))
    (docs / "derivation" / "si-eq99.md").write_text("# gone\n")
    assert stale_pages(docs, pages) == ["derivation/si-eq23.md", "derivation/si-eq99.md"]


def test_every_si4_equation_has_a_page_with_its_verdict(pages, verdicts):
    by_id = {v.id: v for v in verdicts}
    for n in range(3, 39):
        v = by_id[f"si.eq{n}"]
        page = pages[f"derivation/{claim_slug(v.id)}.md"]
        assert page.startswith("# SI §4") and f"**Verdict: {v.verdict}**" in page
        if v.verdict == "corrected":     # the paper's printed form beside ours
            assert "| printed in the paper | ours |" in page
    index = pages["derivation/index.md"]
    assert all(f"({claim_slug(v.id)}.md)" in index for v in verdicts)


def test_step_pages_render_the_computed_objects(pages):
    import sympy as sp

    from nsim_theory.docs.derivation import ascending
    from nsim_theory.symbolic import SIGMA, series_expression, weak_series
    weak = pages["derivation/step-weak.md"]
    assert ascending(series_expression(weak_series(None, sp.Rational(5, 2))), SIGMA) in weak
    assert r"\sqrt{2} \sqrt{\sigma} + \frac{\sqrt{2} \sigma^{\frac{3}{2}}}{4} - \frac{\sqrt{2} \sigma^{\frac{5}{2}}}{32}" in weak
    from nsim_theory.symbolic import SIGMA, closed_chain
    feff = closed_chain("exponential", seconds=300).feff      # the hand-derived sqrt(sigma (sigma + 2))
    assert sp.simplify(feff - sp.sqrt(SIGMA * (SIGMA + 2))) == 0
    assert sp.latex(feff) in pages["derivation/step-maps.md"]
    for step in ("model", "maps", "weak", "strong", "consequences"):
        assert "## Verdicts of this step" in pages[f"derivation/step-{step}.md"]


def test_the_strict_build_passes_and_wraps_the_math(pages, tmp_path):
    summary = build(tmp_path / "site", source=DOCS, pages=pages, figures=False)
    assert summary["warnings"] == [] and summary["tutorials_run"] is False
    site = tmp_path / "site"
    eq23 = (site / "derivation" / "si-eq23.html").read_text()
    assert 'class="arithmatex"' in eq23 and "Verdict: corrected" in eq23
    # the sympy string of the checks table is code, not emphasis
    assert "<code>sqrt(a2)*sqrt(sigma)/sqrt(a3) + sigma**(3/2)*(a2**2*a3**2" in eq23
    assert not re.search(r"<(em|strong)>[^<]*a\d", eq23)
    api = (site / "api" / "nsim_theory.html").read_text()
    assert "effective_force" in api and "F_eff(sigma)" in api      # from the docstring
    for page in ("lattice", "inference", "numeric", "reference-data", "catalog", "claims-table", "nsim3d",
                 "reference/cli", "notes/nsim3d-runs", "howto/run-a-scene", "generated/tutorials/t1_own_law"):
        assert (site / f"{page}.html").exists(), page
    assert (site / "benchmarks" / "index.html").exists()
    assert "katex.min.js" in (site / "index.html").read_text()


def test_values_with_markdown_syntax_are_shown_as_code_or_escaped():
    import markdown

    from nsim_theory.docs.derivation import md_value
    row = "| " + " | ".join(md_value(v) for v in ("a2**2*a5", "sqrt(2)/4", "k_lin over k_nl", "*not* bold",
                                                   "a | b", True)) + " |"
    html = markdown.markdown("| a | b | c | d | e | f |\n|---|---|---|---|---|---|\n" + row, extensions=["tables"])
    assert "<em>" not in html and "<strong>" not in html
    assert "<code>a2**2*a5</code>" in html and "<code>sqrt(2)/4</code>" in html
    assert "k_lin over k_nl" in html and "*not* bold" in html and html.count("<td>") == 6


def test_the_cli_reference_has_every_subcommand_with_its_help(pages):
    from nsim_theory.docs.cli_reference import commands
    page = pages["reference/cli.md"]
    cmds = commands()
    names = [name for name, _, _ in cmds]
    assert {"nsim verify", "nsim infer", "nsim scene run", "nsim scene sweep", "nsim reference check",
            "nsim docs"} <= set(names)
    for name, parser, _ in cmds:
        assert f"\n## {name}\n" in page, name
        assert f"usage: {parser.prog}" in page                # its help, verbatim
        for action in parser._actions:                       # every option of every command
            for flag in action.option_strings:
                assert flag in page, (name, flag)


def test_the_cli_reference_has_each_scenes_own_options(pages, capsys, monkeypatch):
    from lattice.run import preset_options
    from lattice.scenes import PRESETS

    from nsim_theory.docs.cli_reference import WIDTH
    page = pages["reference/cli.md"]
    monkeypatch.setenv("COLUMNS", str(WIDTH + 2))        # the page's width
    for scene in PRESETS:
        for verb in ("run", "sweep"):
            assert main(["scene", verb, scene, "--help"]) == 0
            shown = capsys.readouterr().out.rstrip()
            assert f"usage: nsim scene {verb} {scene} " in shown
            heading = f"\n### nsim scene {verb} {scene}\n"
            assert heading in page, heading
            assert f"(#nsim-scene-{verb}-{scene})" in page              # linked from the scenes' table
            section = page.split(heading, 1)[1].split("\n#", 1)[0]
            assert f"```text\n{shown}\n```" in section, (verb, scene)  # its help, verbatim
            for key in preset_options(scene):                          # every key of the scene's presets
                assert f"--{key.replace('_', '-')}" in section, (verb, scene, key)


def test_flags_are_checked_before_any_work(capsys, tmp_path):
    for argv, msg in [(["docs", "--update", "--no-figures"], "--no-figures applies to --out only"),
                      (["docs", "--out", str(tmp_path), "--series-order", "x"], "--series-order expects"),
                      (["docs", "--check", "--source", str(tmp_path / "none")], "is not a folder")]:
        assert main(argv) == 2
        assert msg in capsys.readouterr().err
    # the three modes exclude each other (argparse): exit 2 and one line, like every usage error
    assert main(["docs", "--update", "--check"]) == 2
    err = capsys.readouterr().err
    assert "not allowed with" in err and err.count("\n") == 1
