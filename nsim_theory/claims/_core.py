"""The claim machinery: checks, outcomes, verdicts and the registry (no mathematics here)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

from ..errors import NsimError

__all__ = ["Check", "Outcome", "Verdict", "Claim", "REGISTRY", "VERDICTS", "claim", "verify", "verdict_from",
           "symbolic", "numeric"]

VERDICTS = ("holds", "fails", "corrected", "undecided")
KINDS = ("symbolic", "numeric")
FORMS = ("printed", "corrected")


@dataclass(frozen=True)
class Check:
    """One test of a statement: how (``method``), what it found (``value``), whether it survived.

    ``kind`` is ``symbolic`` (a sympy derivation) or ``numeric`` (an evaluation by a
    route other than the one the derivation or the library took); ``form`` says which
    statement it tests: the ``printed`` one or the ``corrected`` one.
    """

    kind: str
    method: str
    value: str
    passed: bool
    form: str = "printed"

    def __post_init__(self) -> None:
        if self.kind not in KINDS or self.form not in FORMS:
            raise ValueError(f"a check is one of {KINDS} on one of {FORMS}, got {self.kind!r}, {self.form!r}")
        object.__setattr__(self, "passed", bool(self.passed))

    def as_dict(self) -> dict:
        return {"kind": self.kind, "method": self.method, "value": self.value, "passed": self.passed,
                "form": self.form}


def symbolic(method: str, value, passed: bool, form: str = "printed") -> Check:
    return Check("symbolic", method, str(value), passed, form)


def numeric(method: str, value, passed: bool, form: str = "printed") -> Check:
    return Check("numeric", method, str(value), passed, form)


@dataclass(frozen=True)
class Outcome:
    """What a claim's checks found, with a correct form where the printed one fails."""

    evidence: str
    checks: tuple[Check, ...] = ()
    correct_form: str | None = None
    details: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "checks", tuple(self.checks))


@dataclass(frozen=True)
class Verdict:
    id: str
    source: str
    statement: str
    verdict: str
    correct_form: str | None
    evidence: str
    details: dict
    seconds: float
    checks: tuple[Check, ...] = ()

    def as_dict(self) -> dict:
        return {"id": self.id, "source": self.source, "statement": self.statement,
                "verdict": self.verdict, "correct_form": self.correct_form,
                "evidence": self.evidence, "checks": [c.as_dict() for c in self.checks],
                "details": self.details, "seconds": round(self.seconds, 3)}


def verdict_from(out: Outcome) -> str:
    """The verdict the checks imply (the only place verdicts are made).

    ``holds``: every check of the printed form passed; ``corrected``: one failed and the
    correct form has checks that all passed; ``fails``: one failed and no correct form
    survived; ``undecided``: no check of the printed form ran.
    """
    printed = [c for c in out.checks if c.form == "printed"]
    corrected = [c for c in out.checks if c.form == "corrected"]
    if not printed:
        return "undecided"
    if all(c.passed for c in printed):
        return "holds"
    if out.correct_form and corrected and all(c.passed for c in corrected):
        return "corrected"
    return "fails"


@dataclass(frozen=True)
class Claim:
    id: str
    source: str
    statement: str
    check: Callable[[], Outcome]

    def verify(self) -> Verdict:
        start = time.perf_counter()
        try:
            out = self.check()
        except (NsimError, ArithmeticError, ValueError, TimeoutError) as exc:
            out = Outcome(f"the check could not run: {type(exc).__name__}: {exc}")
        return Verdict(self.id, self.source, self.statement, verdict_from(out), out.correct_form, out.evidence,
                       out.details, time.perf_counter() - start, out.checks)


REGISTRY: dict[str, Claim] = {}


def claim(id: str, source: str, statement: str):
    """Register the decorated check as claim ``id`` (in the order the modules are imported)."""
    def register(fn: Callable[[], Outcome]) -> Callable[[], Outcome]:
        if id in REGISTRY:
            raise ValueError(f"claim {id} registered twice")
        REGISTRY[id] = Claim(id, source, statement, fn)
        return fn
    return register


def verify(ids: Iterable[str] | None = None,
           progress: Callable[[Verdict], None] | None = None) -> list[Verdict]:
    """Check the claims ``ids`` (default: all, in the paper's order)."""
    chosen = list(REGISTRY) if ids is None else list(ids)
    unknown = [i for i in chosen if i not in REGISTRY]
    if unknown:
        raise KeyError(f"unknown claim id(s) {unknown}; known: {', '.join(REGISTRY)}")
    out = []
    for cid in chosen:
        v = REGISTRY[cid].verify()
        out.append(v)
        if progress is not None:
            progress(v)
    return out
