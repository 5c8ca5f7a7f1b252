import pytest

from nsim_theory.claims import REGISTRY, VERDICTS, Outcome, verdict_from, verify


@pytest.fixture(scope="module")
def verdicts():
    return {v.id: v for v in verify()}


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


@pytest.mark.parametrize("printed, corrected, form, expected", [
    (True, None, None, "holds"), (False, True, "x", "corrected"), (False, True, None, "fails"),
    (False, False, "x", "fails"), (None, True, "x", "undecided"),
])
def test_verdict_mapping(printed, corrected, form, expected):
    assert verdict_from(Outcome(printed, "e", corrected, form)) == expected


def test_a_check_that_crashes_is_undecided_not_hidden(monkeypatch):
    from nsim_theory import claims

    def boom():
        raise ArithmeticError("no")
    c = claims.Claim("t", "test", "s", boom)
    v = c.verify()
    assert v.verdict == "undecided" and "no" in v.evidence
