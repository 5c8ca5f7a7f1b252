import pytest

from nsim_theory.claims import REGISTRY, VERDICTS, Check, Outcome, verdict_from


@pytest.fixture(scope="module")
def verdicts(all_verdicts):
    return {v.id: v for v in all_verdicts}


def test_every_numbered_equation_of_si4_and_eq1_is_registered():
    ids = set(REGISTRY)
    missing = [f"si.eq{n}" for n in range(3, 39) if f"si.eq{n}" not in ids]
    assert not missing and "main.eq1" in ids


def test_every_claim_has_a_verdict_and_evidence(verdicts):
    for v in verdicts.values():
        assert v.verdict in VERDICTS
        assert v.evidence and v.statement
        if v.verdict == "corrected":
            assert v.correct_form
    assert not [v.id for v in verdicts.values() if v.verdict == "undecided"]


# What the derivations found; a change here is a change in what the library claims about the paper.
CORRECTED = {"si.eq23", "si.eq25", "si.eq30", "si.eq33", "si.eq35", "si.eq38", "si.4.3.3.wlc", "si.4.3.3.iff"}


def test_the_paper_errors_found(verdicts):
    assert {i for i, v in verdicts.items() if v.verdict == "corrected"} == CORRECTED
    assert all(v.verdict == "holds" for i, v in verdicts.items() if i not in CORRECTED)


def test_eq23_correct_form_has_the_sqrt_a2_over_a3_prefactor(verdicts):
    assert verdicts["si.eq23"].correct_form.startswith("sqrt(a2)*sqrt(sigma)/sqrt(a3)")


def test_every_claim_has_a_derivation_and_a_check_by_another_route(verdicts):
    for v in verdicts.values():
        kinds = {c.kind for c in v.checks if c.form == "printed"}
        assert kinds == {"symbolic", "numeric"}, (v.id, kinds)
        assert all(c.method and c.value for c in v.checks), v.id
        if v.verdict == "corrected":
            assert {c.kind for c in v.checks if c.form == "corrected"}, v.id


def test_verdicts_follow_from_the_checks(verdicts):
    for v in verdicts.values():
        printed = [c.passed for c in v.checks if c.form == "printed"]
        corrected = [c.passed for c in v.checks if c.form == "corrected"]
        if v.verdict == "holds":
            assert all(printed)
        else:
            assert v.verdict == "corrected" and not all(printed) and corrected and all(corrected)


def _c(passed, form="printed", kind="numeric"):
    return Check(kind, "m", "v", passed, form)


@pytest.mark.parametrize("checks, form, expected", [
    ([_c(True), _c(True, kind="symbolic")], None, "holds"),
    ([_c(False), _c(True, "corrected")], "x", "corrected"),
    ([_c(False), _c(True, "corrected")], None, "fails"),
    ([_c(False), _c(False, "corrected")], "x", "fails"),
    ([_c(False)], "x", "fails"),                       # a correct form without checks is not believed
    ([], "x", "undecided"), ([_c(True, "corrected")], "x", "undecided"),
])
def test_verdict_mapping(checks, form, expected):
    assert verdict_from(Outcome("e", checks, form)) == expected


def test_a_check_is_one_of_two_kinds():
    with pytest.raises(ValueError):
        Check("guess", "m", "v", True)


def test_a_check_that_crashes_is_undecided_not_hidden(monkeypatch):
    from nsim_theory import claims

    def boom():
        raise ArithmeticError("no")
    c = claims.Claim("t", "test", "s", boom)
    v = c.verify()
    assert v.verdict == "undecided" and "no" in v.evidence


def test_the_independent_route_uses_nothing_of_the_exact_module(monkeypatch):
    """The numeric checks' own chain must work with nsim_theory.exact's root finder broken."""
    import mpmath
    from nsim_theory import exact
    from nsim_theory.claims import _tools
    from nsim_theory.laws import Law

    def broken(*a, **k):
        raise AssertionError("the independent route called nsim_theory.exact")
    monkeypatch.setattr(exact, "invert_increasing", broken)
    monkeypatch.setattr(exact, "feff_exact", broken)
    with mpmath.workdps(40):
        p = _tools.chain(Law("exponential", mu=50), "2.5")
        # F_eff = sqrt(sigma (sigma + 2)) in closed form
        assert abs(p.feff / mpmath.sqrt(mpmath.mpf("2.5") * mpmath.mpf("4.5")) - 1) < mpmath.mpf("1e-35")
        s, x = _tools.S(Law("wlc"), 1000)
        assert abs(mpmath.diff(Law("wlc").mp.f, x) / 1000 - 1) < mpmath.mpf("1e-30")


def test_the_iff_claim_names_the_whole_class_and_is_checked_on_both_sides(verdicts):
    v = verdicts["si.4.3.3.iff"]
    assert v.verdict == "corrected"
    form = v.correct_form
    assert "S(k/q)" in form and "L(k/q)/L(k)" in form and "regularly varying" in form and "periodic" in form
    text = " ".join(c.method + " " + c.value for c in v.checks)
    assert "log_stiffening" in text and "A = 0" in text                    # a slowly varying factor
    assert "period log 3" in text                                          # a law without a limit
    assert all(c.passed for c in v.checks if c.form == "corrected")
    assert not all(c.passed for c in v.checks if c.form == "printed")


def test_strong_regime_reports_a_slowly_varying_factor():
    from nsim_theory import Law
    from nsim_theory.symbolic import strong_regime
    st = strong_regime(Law("log_stiffening"))
    assert st.A == 0 and st.power_law is False and st.b == 2
    assert any("not asymptotically A k^alpha" in n for n in st.notes)
    assert strong_regime(Law("powerlaw_buckling")).power_law is True


def test_strong_rate_table_is_computed(tmp_path):
    from nsim_theory.report import strong_rates, strong_rates_figure, strong_rates_markdown
    # exp(50x)-1: F_eff/sigma = sqrt(1 + 2/sigma), within 1 % from sigma ~ 100 on: 1e4 on this grid
    r = strong_rates(["exponential"], decades=range(0, 21, 4), far=())
    e = r["exponential"]
    assert e["within"][0.01] == 4 and e["exact_departs"] is None
    assert abs(e["gap"][0] - (3 ** 0.5 - 1)) < 1e-12                     # sigma = 1: sqrt(3)
    assert "| exponential | `1` | 1e4 |" in strong_rates_markdown(r, "test")
    assert strong_rates_figure(tmp_path / "r.png", r).read_bytes()[:4] == b"\x89PNG"
