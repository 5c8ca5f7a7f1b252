"""Derivation pages of SI §4: one per claim, one per step, all computed (sympy, claims registry)."""

from __future__ import annotations

import math
import re
from functools import lru_cache

import sympy as sp

from ..catalog import CATALOG
from ..laws import Law, X

__all__ = ["STEPS", "step_of", "claim_pages", "step_pages", "claim_slug"]

# the steps of the derivation and which claims belong to each (by the section their source names)
STEPS = {
    "model": ("The two-spring model (SI §4.1)", "§4.1"),
    "maps": ("The maps of Eq. 16 and their composition (SI §4.2)", "§4.2"),
    "weak": ("The weak-regime series (SI §4.3.1)", "§4.3.1"),
    "strong": ("The strong-regime argument (SI §4.3.2)", "§4.3.2"),
    "consequences": ("Consequences for f (SI §4.3.3)", "§4.3.3"),
    "conditions": ("Conditions for NSIM (SI §4.3) and main-text claims", None),
}
_LAWS = [n for n in CATALOG if n != "linear"]
#: time limit of sympy's closed forms here: generous, so that what a page shows does not depend on
#: the machine's speed (concluding that wlc has none takes sympy many seconds)
_SYMPY_SECONDS = 300.0


def step_of(source: str) -> str:
    """The step a claim belongs to, from the section in its source ("SI §4.3.1 Eq. 17")."""
    for key, (_, sec) in STEPS.items():
        if sec and re.search(re.escape(sec) + r"(\s|$)", source):
            return key
    return "conditions"


def md_text(text: str) -> str:
    """Plain text safe in Markdown: brackets are not links, pipes do not split tables."""
    return text.replace("\n", " ").replace("[", "\\[").replace("]", "\\]").replace("|", "\\|")


_EXPRESSION = re.compile(r"\*\*|\w\s*[*/^]\s*[\w(]|\w\(")
_ESCAPE = re.compile(r"([\\`*_$])")


def md_value(value) -> str:
    """A value in a Markdown table cell: an expression (``a2**2*a5``, ``sqrt(2)/4``) as a code span,
    prose with Markdown's special characters escaped (``k_lin`` stays ``k_lin``, not emphasis)."""
    text = str(value).replace("\n", " ").strip()
    if _EXPRESSION.search(text) or (text and " " not in text and _ESCAPE.search(text)):
        return f"`{text}`" if "`" not in text else f"`` {text} ``"
    return md_text(_ESCAPE.sub(r"\\\1", text)).replace("<", "&lt;").replace(">", "&gt;")


def claim_slug(cid: str) -> str:
    return cid.replace(".", "-")


def _is_math(text: str) -> bool:
    return "\\" in text or "^" in text or "_{" in text


def _math(text: str, display: bool = False) -> str:
    text = text.strip()
    if not _is_math(text):
        return text
    return f"$$\n{text}\n$$" if display else f"${text}$"


def _lx(expr) -> str:
    return sp.latex(expr)


def ascending(expr, var) -> str:
    """LaTeX of a sum with its terms in ascending powers of ``var`` (series read low order first)."""
    terms = sorted(sp.Add.make_args(sp.expand(expr)), key=lambda t: sp.Rational(t.as_coeff_exponent(var)[1]))
    out = ""
    for t in terms:
        lt = sp.latex(t)
        out += lt if not out else (f" {lt}" if lt.startswith("-") else f" + {lt}")
    return out


def _checks_markdown(verdict) -> list[str]:
    """Per-claim checks, when the registry provides them (``checks``: a list of dicts or objects)."""
    checks = getattr(verdict, "checks", None)
    if not checks:
        return []
    rows = []
    for c in checks:
        d = c if isinstance(c, dict) else (c.as_dict() if hasattr(c, "as_dict") else vars(c))
        rows.append(d)
    keys = list(dict.fromkeys(k for d in rows for k in d))
    out = ["## Checks", "", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for d in rows:
        out.append("| " + " | ".join(md_value(d.get(k, "")) for k in keys) + " |")
    return out + [""]


def claim_page(v) -> str:
    """The page of one claim: printed form, ours where it differs, verdict, evidence, checks."""
    step = step_of(v.source)
    lines = [f"# {v.source}: `{v.id}`", "",
             f"**Verdict: {v.verdict}** — part of [{STEPS[step][0]}](step-{step}.md).", ""]
    if v.correct_form and v.verdict in ("corrected", "fails"):
        ours = v.correct_form if _is_math(v.correct_form) else _lx(sp.sympify(v.correct_form))
        lines += ["| printed in the paper | ours |", "|---|---|",
                  f"| {_math(v.statement)} | ${ours}$ |", ""]
    else:
        lines += ["As printed in the paper (and as derived):", "", _math(v.statement, display=True), ""]
    lines += ["## Evidence", "", md_text(v.evidence), ""]
    lines += _checks_markdown(v)
    if v.details:
        lines += ["## Details", ""]
        for k, val in v.details.items():
            lines.append(f"- `{k}`: {_detail(val)}")
        lines.append("")
    return "\n".join(lines)


def _detail(val) -> str:
    if isinstance(val, dict):
        return "; ".join(f"{k}: {_detail(v)}" for k, v in val.items())
    if isinstance(val, (list, tuple)):
        return ", ".join(_detail(v) for v in val)
    if isinstance(val, float):
        return f"{val:.6g}"
    return f"`{val}`"


def claim_pages(verdicts) -> dict[str, str]:
    return {f"derivation/{claim_slug(v.id)}.md": claim_page(v) for v in verdicts}


# ---------------------------------------------------------------------------- steps
def _verdict_table(verdicts, step: str) -> list[str]:
    rows = [v for v in verdicts if step_of(v.source) == step]
    out = ["## Verdicts of this step", "", "| claim | source | verdict |", "|---|---|---|"]
    out += [f"| [`{v.id}`]({claim_slug(v.id)}.md) | {v.source} | **{v.verdict}** |" for v in rows]
    return out + [""]


def _model() -> list[str]:
    f = sp.Function("f")
    g, x, t = sp.symbols("gamma x t", real=True)
    E = lambda u: sp.Integral(f(t), (t, 0, u))  # noqa: E731 - the spring energy, E' = f
    U = (E(g + x) + E(g - x)) / 2
    F = sp.diff(U, x).doit()
    sigma = sp.diff(2 * sp.Integral(f(t) / 2, (t, 0, g)), g).doit()
    F_ref = F.subs(g, 0)
    k_lin = sp.diff(F, x).subs(x, 0).doit()
    k_nl = sp.simplify(sp.diff(F, x).subs(g, 0).doit())
    eq = lambda lhs, rhs: f"$${lhs} = {_lx(rhs)}$$"  # noqa: E731
    return ["Two half-springs of law f/2 each, prestretched by γ and probed by a displacement x, store "
            "the energy below; every line is computed by sympy from it (f is an undefined function).", "",
            eq(r"U(x, \gamma)", U), "", eq(r"\sigma(\gamma) = \frac{d}{d\gamma}\, 2\int_0^\gamma \frac{f}{2}", sigma), "",
            eq(r"F(x, \gamma) = \partial_x U", F), "", eq(r"F_{ref}(x) = F(x, 0)", F_ref), "",
            eq(r"k_{lin}(\gamma) = \partial_x F(0, \gamma)", k_lin), "",
            eq(r"k_{nl}(x) = \partial_x F(x, 0)", k_nl), ""]


def _maps() -> list[str]:
    from ..symbolic import closed_chain
    lines = ["The chain of SI Eq. 16, σ → γ = f⁻¹(σ) → k_lin = f'(γ) ≡ k_nl = f̃'(x_eff) → x_eff → F_eff = f̃(x_eff), "
             "and its composition (Eq. 15), for each catalog law: sympy inverts f and f̃' where it can, keeping "
             "the branch that is real, positive and solves the equation (`nsim_theory.symbolic.closed_chain`).", ""]
    for name in _LAWS:
        law = Law(name)
        cf = closed_chain(law, seconds=_SYMPY_SECONDS)
        lines += [f"### `{name}`", "", f"$$f(x) = {_lx(law.f)}, \\qquad \\tilde f(x) = {_lx(sp.simplify(law.odd))}, "
                  f"\\qquad \\tilde f'(x) = {_lx(sp.simplify(law.dodd))}$$", ""]
        if cf.gamma is not None:
            lines += [f"$$\\gamma(\\sigma) = f^{{-1}}(\\sigma) = {_lx(cf.gamma)}$$", "",
                      f"$$k_{{lin}}(\\sigma) = f'(\\gamma) = {_lx(cf.k_lin)}$$", ""]
        if cf.x_eff is not None:
            lines += [f"$$x_{{eff}}(\\sigma) = (\\tilde f')^{{-1}}(k_{{lin}}) = {_lx(cf.x_eff)}$$", "",
                      f"$$F_{{eff}}(\\sigma) = \\tilde f(x_{{eff}}) = {_lx(cf.feff)}$$", ""]
        if cf.note:
            lines += [f"No closed form beyond this point: {cf.note} (the exact and float64 routes still "
                      "evaluate it; see the numeric docs).", ""]
    return lines


def _weak(order: str) -> list[str]:
    from ..symbolic import general_law_expression, series_expression, taylor_coefficients, weak_series
    n = 5
    gen = general_law_expression(n)
    odd = sp.expand((gen - gen.subs(X, -X)) / 2)
    poly = lambda cs: sum(c * X**i for i, c in enumerate(cs))  # noqa: E731
    from ..symbolic import SIGMA
    terms = weak_series(None, sp.Rational(order))
    lines = [f"The general law of SI Eq. 17 (k0 = 1, coefficients a_n symbolic, a2, a3 > 0), its Taylor "
             f"expansions, and F_eff's weak-regime (Puiseux) series through σ^({order}), all computed by "
             "`nsim_theory.symbolic` (`nsim docs --series-order` sets the order).", "",
             f"$$f(x) = {ascending(gen, X)} + \\dots$$", "",
             f"$$f'(x) = {ascending(poly(taylor_coefficients(sp.diff(gen, X), 2)), X)} + \\dots$$", "",
             f"$$\\tilde f(x) = {ascending(poly(taylor_coefficients(odd, 4)), X)} + \\dots$$", "",
             f"$$\\tilde f'(x) = {ascending(poly(taylor_coefficients(sp.diff(odd, X), 3)), X)} + \\dots$$", "",
             f"$$F_{{eff}}(\\sigma) = {ascending(series_expression(terms), SIGMA)} + \\dots$$", "",
             "Per catalog law (its own coefficients; the leading power is computed, not assumed):", "",
             "| law | series |", "|---|---|"]
    for name in _LAWS:
        try:
            s = ascending(series_expression(weak_series(Law(name), sp.Rational(order))), SIGMA)
        except Exception as exc:  # a law without a weak regime says why
            s = None
            lines.append(f"| `{name}` | {type(exc).__name__}: {exc} |")
        if s is not None:
            lines.append(f"| `{name}` | ${s}$ |")
    return lines + [""]


def _strong() -> list[str]:
    from ..symbolic import strong_regime
    lines = ["For each law, by limits (`nsim_theory.symbolic.strong_regime`): c from lim f(−x)/f(x) = −c (the "
             "corrected Eq. 25), q = (1 + c)/2, α = lim f'²/(f f''), and b = lim F_eff/σ = q^(1−α).", "",
             "| law | f' → ∞ (Eq. 24) | c | q | α | b |", "|---|---|---|---|---|---|"]
    for name in _LAWS:
        st = strong_regime(Law(name))
        cell = lambda e: "—" if e is None else f"${_lx(e)}$"  # noqa: E731
        lines.append(f"| `{name}` | {'yes' if st.stiffness_diverges else 'no'} | {cell(st.c)} | {cell(st.q)} | "
                     f"{cell(st.alpha)} | {cell(st.b)} |")
    return lines + [""]


@lru_cache(maxsize=None)
def _growth(name: str):
    """(alpha, the exponent of f's growth measured by a limit, the kind of growth)."""
    from ..symbolic import strong_regime
    law = Law(name)
    st = strong_regime(law)
    fp = law.branch(+1)
    hi = law.domain[1]
    if math.isinf(hi):
        if sp.limit(sp.log(fp) / X, X, sp.oo) not in (0, sp.oo):
            return st.alpha, sp.limit(sp.log(fp) / X, X, sp.oo), "exponential"
        return st.alpha, sp.limit(sp.log(fp) / sp.log(X), X, sp.oo), "power of x"
    xi = sp.nsimplify(hi)
    return st.alpha, sp.limit(sp.log(fp) / -sp.log(xi - X), X, xi, "-"), f"power of 1/({_lx(xi)} - x)"


def _consequences() -> list[str]:
    lines = ["SI Eq. 38 ties α to how f grows at the end of its domain. For each law the growth is measured by "
             "a sympy limit (lim log f / log x, or lim log f / log(1/(x∞ − x)) at a finite end, or lim log f / x for "
             "exponential growth) and set beside α = lim f'²/(f f''):", "",
             "| law | α | growth of f | measured exponent (or rate) | α/(α−1) | α/(1−α) |",
             "|---|---|---|---|---|---|"]
    for name in _LAWS:
        alpha, expo, kind = _growth(name)
        a1 = "—" if alpha == 1 else f"${_lx(sp.simplify(alpha / (alpha - 1)))}$"
        a2 = "—" if alpha == 1 else f"${_lx(sp.simplify(alpha / (1 - alpha)))}$"
        lines.append(f"| `{name}` | ${_lx(alpha)}$ | {kind} | ${_lx(expo)}$ | {a1} | {a2} |")
    lines += ["", "So α > 1 goes with f ~ x^(α/(α−1)) (an unbounded domain) and α < 1 with f ~ (x∞ − x)^(−α/(1−α)) "
              "(a finite one), α = 1 with exponential growth — the pairing of the corrected Eq. 38 (see its page).", ""]
    return lines


def step_pages(verdicts, series_order: str = "5/2") -> dict[str, str]:
    bodies = {"model": _model, "maps": _maps, "weak": lambda: _weak(series_order), "strong": _strong,
              "consequences": _consequences, "conditions": lambda: []}
    pages = {}
    for key, (title, _) in STEPS.items():
        lines = [f"# {title}", ""] + bodies[key]() + _verdict_table(verdicts, key)
        pages[f"derivation/step-{key}.md"] = "\n".join(lines)
    index = ["# The derivation of SI §4, checked", "",
             "Every equation and claim of SI §4 (and main-text Eq. 1) has a page with its verdict, computed by "
             "`nsim verify` (a sympy derivation and an independent mpmath check decide it); the steps render the "
             "sympy objects the library computes.", "", "## Steps", ""]
    index += [f"- [{title}](step-{key}.md)" for key, (title, _) in STEPS.items()]
    index += ["", "## Every claim", "", "| claim | source | verdict |", "|---|---|---|"]
    index += [f"| [`{v.id}`]({claim_slug(v.id)}.md) | {v.source} | **{v.verdict}** |" for v in verdicts]
    pages["derivation/index.md"] = "\n".join(index) + "\n"
    return pages
