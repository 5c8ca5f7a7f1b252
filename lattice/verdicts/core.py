"""The 3D claim machinery: a value over seeds (:class:`Estimate`), a check that the interval decides
or leaves open (:class:`Check`), a claim (:class:`SceneClaim`) and its computed
:class:`SceneVerdict`; no physics here.

A check compares an interval with a bound: it passes when the whole interval lies on the
statement's side, fails when the whole interval lies on the other side, and is undecided
(``passed`` None) when the interval holds the bound. The verdict is computed from the checks by
:func:`verdict_from`, the only place verdicts are made.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from scipy import stats

from nsim_theory.errors import NsimError

from ..scenes import SceneRecord

__all__ = ["VERDICTS", "Estimate", "over_seeds", "Check", "at_least", "at_most", "within", "Outcome",
           "SceneClaim", "SceneVerdict", "REGISTRY", "scene_claim", "verdict_from", "records_of"]

#: holds: every check of the paper's statement passed; deviates: one failed (``corrected`` then says
#: what the records do support); undecided: no check failed but one could not be decided, or none ran
VERDICTS = ("holds", "deviates", "undecided")


@dataclass(frozen=True)
class Estimate:
    """One number over seeds: the mean of the per-seed values and its 95 % interval (Student t
    over the seeds when there are two or more; with one seed, that seed's own interval when the
    quantity has one, else none)."""

    value: float
    interval: tuple[float, float]
    per_seed: tuple[float, ...]
    seeds: tuple[int, ...]
    interval_kind: str

    @property
    def n(self) -> int:
        return len(self.seeds)

    def as_dict(self) -> dict:
        return {"value": _num(self.value), "interval": [_num(v) for v in self.interval],
                "per_seed": [_num(v) for v in self.per_seed], "seeds": list(self.seeds),
                "interval_kind": self.interval_kind}

    def text(self, digits: int = 3) -> str:
        lo, hi = self.interval
        if not math.isfinite(self.value):
            return "n/a"
        span = f" [{lo:.{digits}g}, {hi:.{digits}g}]" if math.isfinite(lo) and math.isfinite(hi) else ""
        return f"{self.value:.{digits}g}{span}"


def _num(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def over_seeds(values: Sequence[float], seeds: Sequence[int], *,
               own_interval: tuple[float, float] | None = None, confidence: float = 0.95,
               log: bool = False) -> Estimate:
    """The :class:`Estimate` of per-seed ``values`` (NaN values are left out, with their seeds);
    ``own_interval`` is the single seed's interval, used when only one seed has a value.

    ``log``: for a positive quantity that varies by factors between seeds (a ratio of
    stiffnesses): the geometric mean, with the Student t interval of the mean of the logs taken
    back (a ratio's interval then never reaches below 0)."""
    pairs = [(float(v), int(s)) for v, s in zip(values, seeds) if v is not None and math.isfinite(v)
             and (v > 0 or not log)]
    vals = np.array([v for v, _ in pairs])
    used = tuple(s for _, s in pairs)
    if len(vals) == 0:
        return Estimate(math.nan, (math.nan, math.nan), (), (), "no seed gave a value")
    mean = float(np.exp(np.log(vals).mean())) if log else float(vals.mean())
    if len(vals) == 1:
        if own_interval is not None and all(math.isfinite(x) for x in own_interval):
            return Estimate(mean, (float(own_interval[0]), float(own_interval[1])), tuple(vals), used,
                            f"seed {used[0]}'s own 95 % interval")
        return Estimate(mean, (math.nan, math.nan), tuple(vals), used, "one seed: no interval")
    t = np.log(vals) if log else vals
    half = float(stats.t.ppf(0.5 + confidence / 2, len(vals) - 1) * t.std(ddof=1) / math.sqrt(len(vals)))
    if log:
        return Estimate(mean, (mean * math.exp(-half), mean * math.exp(half)), tuple(vals), used,
                        f"geometric mean, Student t of the logs over {len(vals)} seeds (95 %)")
    return Estimate(mean, (mean - half, mean + half), tuple(vals), used,
                    f"Student t over {len(vals)} seeds (95 %)")


@dataclass(frozen=True)
class Check:
    """One test of a statement on an interval: ``passed`` True or False when the interval decides
    it, None when it holds the bound. ``form`` is ``printed`` (the paper's statement) or
    ``corrected`` (the statement the records support)."""

    method: str
    value: str
    passed: bool | None
    form: str = "printed"
    kind: str = "numeric"

    def as_dict(self) -> dict:
        return {"kind": self.kind, "method": self.method, "value": self.value, "passed": self.passed,
                "form": self.form}


def _bounds(est: Estimate) -> tuple[float, float] | None:
    """The interval a check reads: the estimate's, or a single seed's value where it has none."""
    lo, hi = est.interval
    if math.isfinite(lo) and math.isfinite(hi):
        return lo, hi
    if est.n == 1 and math.isfinite(est.value):
        return est.value, est.value
    return None


def _decide(est: Estimate, inside: Callable[[float, float], bool | None]) -> bool | None:
    b = _bounds(est)
    return None if b is None else inside(*b)


def at_least(est: Estimate, bound: float, method: str, form: str = "printed") -> Check:
    """The check ``value >= bound`` on the estimate's interval."""
    return Check(f"{method}: interval >= {bound:g}", est.text(),
                 _decide(est, lambda lo, hi: True if lo >= bound else False if hi < bound else None), form)


def at_most(est: Estimate, bound: float, method: str, form: str = "printed") -> Check:
    """The check ``value <= bound`` on the estimate's interval."""
    return Check(f"{method}: interval <= {bound:g}", est.text(),
                 _decide(est, lambda lo, hi: True if hi <= bound else False if lo > bound else None), form)


def within(est: Estimate, lo: float, hi: float, method: str, form: str = "printed") -> Check:
    """The check ``lo <= value <= hi``: passed when the interval lies inside, failed when it lies
    wholly outside, undecided when it straddles an end."""
    def inside(a: float, b: float) -> bool | None:
        return True if lo <= a and b <= hi else False if b < lo or a > hi else None
    return Check(f"{method}: interval inside [{lo:g}, {hi:g}]", est.text(), _decide(est, inside), form)


@dataclass(frozen=True)
class Outcome:
    """What a claim's computation found on the records."""

    ours: Estimate | None
    checks: tuple[Check, ...] = ()
    evidence: str = ""
    corrected: str | None = None
    controls: dict[str, Estimate] = field(default_factory=dict)
    beside: dict[str, Estimate] = field(default_factory=dict)   # other selections, for comparison


def verdict_from(checks: Sequence[Check]) -> str:
    """``holds`` when every printed check passed, ``deviates`` when one failed, ``undecided``
    otherwise (one open, or none ran)."""
    printed = [c for c in checks if c.form == "printed"]
    if any(c.passed is False for c in printed):
        return "deviates"
    if printed and all(c.passed is True for c in printed):
        return "holds"
    return "undecided"


@dataclass(frozen=True)
class SceneClaim:
    """A statement of SI §2-3 or Fig. 3, the scene and probes it is judged on, and its computation
    ``compute(records) -> Outcome`` (records: scene name -> that scene's records at one preset)."""

    id: str
    source: str
    statement: str
    paper: str
    scenes: tuple[str, ...]
    selection: str
    compute: Callable[[dict], Outcome]

    def judge(self, records: dict, preset: str) -> SceneVerdict:
        start = time.perf_counter()
        missing = [s for s in self.scenes if not records.get(s)]
        if missing:
            out = Outcome(None, evidence=f"no records of {', '.join(missing)} at preset {preset!r}")
        else:
            try:
                out = self.compute(records)
            except (NsimError, ArithmeticError, ValueError, KeyError, TypeError) as exc:
                out = Outcome(None, evidence=f"the computation could not run: {type(exc).__name__}: {exc}")
        return SceneVerdict(self, preset, out, verdict_from(out.checks), time.perf_counter() - start)


@dataclass(frozen=True)
class SceneVerdict:
    """A claim judged on the records of one preset."""

    claim: SceneClaim
    preset: str
    outcome: Outcome
    verdict: str
    seconds: float
    #: the remote reference NSIM was judged against, when not the scenes' own (lattice.verdicts.rereference)
    reference: str | None = None

    @property
    def id(self) -> str:
        return self.claim.id

    @property
    def evidence(self) -> str:
        return self.outcome.evidence

    @property
    def correct_form(self) -> str | None:
        return self.outcome.corrected if self.verdict == "deviates" else None

    def as_dict(self) -> dict:
        o = self.outcome
        return {"id": self.claim.id, "source": self.claim.source, "statement": self.claim.statement,
                "paper": self.claim.paper, "scenes": list(self.claim.scenes), "selection": self.claim.selection,
                "preset": self.preset, "ours": {**o.ours.as_dict(), "preset": self.preset} if o.ours else None,
                "verdict": self.verdict,
                "corrected": self.correct_form, "evidence": o.evidence,
                "checks": [c.as_dict() for c in o.checks],
                "controls": {k: v.as_dict() for k, v in o.controls.items()},
                "beside": {k: v.as_dict() for k, v in o.beside.items()}, "reference": self.reference,
                "seconds": round(self.seconds, 3)}


#: claim id -> claim, in the paper's order (filled by the claim modules on import)
REGISTRY: dict[str, SceneClaim] = {}


def scene_claim(id: str, source: str, statement: str, paper: str, scenes: tuple[str, ...], selection: str):
    """Register the decorated ``compute(records) -> Outcome`` as claim ``id``."""
    def register(fn: Callable[[dict], Outcome]) -> Callable[[dict], Outcome]:
        if id in REGISTRY:
            raise ValueError(f"3D claim {id} registered twice")
        REGISTRY[id] = SceneClaim(id, source, statement, paper, tuple(scenes), selection, fn)
        return fn
    return register


def records_of(records: dict, scene: str) -> list[SceneRecord]:
    """The records of ``scene`` (in seed order)."""
    return sorted(records.get(scene, []), key=lambda r: r.seed)
