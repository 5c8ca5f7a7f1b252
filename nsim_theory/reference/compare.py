"""Compare a candidate document (another implementation's outputs) with the reference, case by case.

Inputs (law, stresses, network, boundary) must be the reference's; outputs are compared
with each case's tolerance: a value passes when |candidate - reference| <= max(abs,
rel * |reference|). Exact strings (series coefficients, strong-regime limits) must be
equal as sympy expressions, or as numbers to the case's ``rel``. Candidate strings are
parsed with the project's whitelisting parser, never ``eval``-ed, which refuses long strings
and numbers float64 cannot carry; parsing and every sympy step run under a CPU-time limit, so a
candidate cannot make the check run for ever. Every entry of the candidate is accounted for: a
value at a node, direction or stress the reference lacks is a failure, not ignored, and where F_eff
(or a series, or a limit) does not exist the error class must be the reference's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import mpmath
import numpy as np

from ..errors import NsimError
from ..forms import bounded
from ..magnitudes import short

__all__ = ["CaseResult", "CheckReport", "check", "EXACT_SECONDS"]

#: CPU seconds to parse one exact string, and again to compare two
EXACT_SECONDS = 4.0


@dataclass(frozen=True)
class CaseResult:
    """The verdict on one reference case."""

    id: str
    status: str                       # "pass", "fail" or "skip" (not in the candidate)
    compared: int = 0                 # values compared
    error: float | None = None        # the worst error, relative or absolute (None: not numeric)
    tolerance: float | None = None    # the tolerance at that value, of the same kind
    where: str = ""                   # which value the worst error is at
    failures: tuple[str, ...] = ()    # one line per failing value
    measure: str = ""                 # "relative" or "absolute": the kind of the tolerance that applies

    def line(self) -> str:
        if self.status == "skip":
            return f"SKIP {self.id}: not in the candidate file"
        if self.status == "fail":
            more = f" (and {len(self.failures) - 1} more of {self.compared} values)" if len(self.failures) > 1 else ""
            return f"FAIL {self.id}: {self.failures[0]}{more}"
        worst = (f"max {self.measure} error {self.error:.2e} at {self.where} (tolerance {self.tolerance:.2g})"
                 if self.error is not None else "all exact")
        return f"PASS {self.id}: {self.compared} values, {worst}"


@dataclass(frozen=True)
class CheckReport:
    """Per-case results of :func:`check`, in the reference's order (unknown candidate cases last)."""

    results: tuple[CaseResult, ...] = field(default_factory=tuple)

    @property
    def failed(self) -> list[CaseResult]:
        return [r for r in self.results if r.status == "fail"]

    @property
    def passed(self) -> list[CaseResult]:
        return [r for r in self.results if r.status == "pass"]

    @property
    def success(self) -> bool:
        """No case failed and at least one was compared."""
        return not self.failed and bool(self.passed)

    def summary(self) -> str:
        skipped = sum(r.status == "skip" for r in self.results)
        return f"{len(self.passed)} passed, {len(self.failed)} failed, {skipped} skipped"


class _Case:
    """Collects the comparisons of one case."""

    def __init__(self, cid: str):
        self.cid, self.n, self.failures = cid, 0, []
        self.worst: tuple[float, float, float, str, str] | None = None   # (error/allowed, error, tol, kind, where)

    def fail(self, text: str) -> None:
        self.failures.append(text)

    def number(self, where: str, cand, ref, tol: dict) -> None:
        """Compare one value; an error is measured in the kind of the tolerance that applies (the
        larger of ``abs`` and ``rel * |reference|``), and reported in that kind."""
        self.n += 1
        with mpmath.workdps(50):
            try:
                c = mpmath.mpf(str(cand)) if not isinstance(cand, bool) else None
            except (ValueError, TypeError):
                c = None
            if c is None or not mpmath.isfinite(c):
                self.fail(f"{where}: {short(repr(cand), 60)} is not a finite number")
                return
            r = mpmath.mpf(str(ref))
            diff = abs(c - r)
            atol, rtol = mpmath.mpf(tol.get("abs", 0)), mpmath.mpf(tol.get("rel", 0))
            relative = r != 0 and rtol * abs(r) >= atol and rtol > 0
            allowed = max(atol, rtol * abs(r))
            err, limit = (float(diff / abs(r)), float(rtol)) if relative else (float(diff), float(atol))
        kind = "relative" if relative else "absolute"
        if diff > allowed:
            self.fail(f"{where} = {short(str(cand), 60)} differs from the reference {ref}: error {err:.2e} "
                      f"({kind}) > tolerance {limit:.2g}")
        score = float(diff / allowed) if allowed > 0 else (0.0 if diff == 0 else float("inf"))
        if self.worst is None or score > self.worst[0]:
            self.worst = (score, err, limit, kind, where)

    def exact(self, where: str, cand, ref, tol: dict) -> None:
        self.n += 1
        ok, rel, problem = exact_equal(str(cand), str(ref), tol.get("rel", 0.0))
        if ok:
            return
        shown = short(str(cand), 80)
        if problem:
            self.fail(f"{where} = {shown} {problem}")
        else:
            extra = f" (relative difference {rel:.2e} > {tol.get('rel', 0):.2g})" if rel is not None else ""
            self.fail(f"{where} = {shown} is not the reference {ref}{extra}")

    def result(self) -> CaseResult:
        if self.failures:
            return CaseResult(self.cid, "fail", self.n, failures=tuple(self.failures))
        if self.worst is None:
            return CaseResult(self.cid, "pass", self.n)
        _, err, limit, kind, where = self.worst
        return CaseResult(self.cid, "pass", self.n, err, limit, where, measure=kind)


@lru_cache(maxsize=1024)
def parsed(text: str):
    """``(expression, "")``, or ``(None, why)`` when ``text`` cannot be parsed (the whitelisting law
    parser, with its bounds on length and numbers) within :data:`EXACT_SECONDS` of CPU time."""
    from ..parsing import parse_law_expression

    def parse():
        try:
            return parse_law_expression(text), ""
        except NsimError as exc:
            return None, str(exc)
    got = bounded(parse, seconds=EXACT_SECONDS, what="parsing")
    return got.value if got.ok else (None, got.note)


def exact_equal(a: str, b: str, rel: float) -> tuple[bool, float | None, str]:
    """Whether the candidate's exact string ``a`` is the reference's ``b``: as text, as sympy
    expressions, or as numbers within ``rel``. Returns ``(equal, relative difference or None,
    problem)``, the problem saying why ``a`` could not be compared ("cannot be parsed: ...")."""
    import sympy as sp
    if a.strip() == b.strip():
        return True, 0.0, ""
    if "nan" in (a.strip(), b.strip()):
        return False, None, ""
    (ea, why_a), (eb, why_b) = parsed(a), parsed(b)
    if ea is None:
        return False, None, f"cannot be parsed: {why_a}"
    if eb is None:
        return False, None, f"cannot be compared: the reference's {short(b, 60)} cannot be parsed: {why_b}"
    same = bounded(lambda: sp.simplify(ea - eb) == 0, seconds=EXACT_SECONDS, what="simplify")
    if same.ok and same.value:
        return True, 0.0, ""
    if not (ea.is_number and eb.is_number):
        return False, None, "" if same.ok else f"could not be compared with the reference ({same.note})"

    def distance():
        with mpmath.workdps(45):
            va, vb = (mpmath.mpc(str(sp.re(sp.N(e, 45))), str(sp.im(sp.N(e, 45)))) for e in (ea, eb))
            return float(abs(va - vb) / abs(vb)) if vb != 0 else float(abs(va))
    d = bounded(distance, seconds=EXACT_SECONDS, what="evaluating at 45 digits")
    if not d.ok:
        return False, None, f"could not be compared with the reference ({d.note})"
    return d.value <= rel, d.value, ""


def _same_inputs(c: _Case, cand: dict, ref: dict) -> bool:
    """The law (and for lattice cases, network and boundary) must be the reference's."""
    lc, lr = cand.get("law", {}), ref.get("law", {})
    if lc.get("expression") != lr.get("expression"):
        ok, _, problem = exact_equal(str(lc.get("expression")), str(lr.get("expression")), 0.0)
        if not ok:
            why = problem or f"is not the reference's {lr.get('expression')!r}"
            c.fail(f"law.expression {short(repr(lc.get('expression')), 80)} {why}")
            return False
    if [float(v) for v in lc.get("domain", [])] != [float(v) for v in lr.get("domain", [])]:
        c.fail(f"law.domain {lc.get('domain')} is not the reference's {lr.get('domain')}")
        return False
    if ref["kind"] == "series" and cand.get("order") != ref.get("order"):
        c.fail(f"order {cand.get('order')!r} is not the reference's {ref.get('order')!r}")
        return False
    if ref["kind"] == "lattice":
        for part in ("network", "boundary"):
            for key, value in ref[part].items():
                if key in ("nodes", "fixed_positions", "initial_positions"):
                    if not np.allclose(np.asarray(cand[part].get(key, []), float), np.asarray(value, float),
                                       rtol=0, atol=1e-12) or len(cand[part].get(key, [])) != len(value):
                        c.fail(f"{part}.{key} differs from the reference's")
                        return False
                elif cand[part].get(key) != value and key not in ("description", "construction", "seed"):
                    c.fail(f"{part}.{key} differs from the reference's")
                    return False
    return True


class Tolerances:
    """The tolerances a check applies: each case's own, with ``rtol`` replacing every relative
    tolerance (and the number tolerance of exact strings) and ``atol`` every absolute one."""

    def __init__(self, rtol: float | None = None, atol: float | None = None) -> None:
        self.rtol, self.atol = rtol, atol

    def of(self, ref: dict, key: str) -> dict:
        tol = dict(ref["tolerance"].get(key, {}))
        if self.rtol is not None and ("rel" in tol or tol.get("exact") or "abs" not in tol):
            tol["rel"] = self.rtol
        if self.atol is not None and "abs" in tol:
            tol["abs"] = self.atol
        return tol


def _error_classes(c: _Case, what: str, cand_error: str, ref_error: str) -> None:
    """Both say the value does not exist: the reasons (error classes) must be the same."""
    if cand_error != ref_error:
        c.fail(f"{what}: the candidate reports {short(cand_error, 60)} where the reference has {ref_error}")


def _indexed(c: _Case, entries: list, key, label) -> dict:
    """The candidate's ``entries`` by ``key(entry)``, a key given twice failing the case."""
    out: dict = {}
    for e in entries:
        k = key(e)
        if k in out:
            c.fail(f"{label(e)} appears more than once in the candidate")
        out[k] = e
    return out


def _feff(c: _Case, cand: dict, ref: dict, tols: Tolerances) -> None:
    by_sigma = _indexed(c, cand["points"], lambda p: float(p["sigma"]), lambda p: f"sigma={p['sigma']}")
    reference_sigmas = set()
    for p in ref["points"]:
        reference_sigmas.add(float(p["sigma"]))
        q = by_sigma.get(float(p["sigma"]))
        at = f"sigma={p['sigma']}"
        if q is None:
            c.n += 1
            c.fail(f"{at}: missing from the candidate")
            continue
        if "error" in p:
            c.n += 1
            if "error" not in q:
                c.fail(f"{at}: F_eff does not exist here (reference: {p['error']}) but the candidate gives "
                       f"feff = {short(str(q.get('feff')), 60)}")
            else:
                _error_classes(c, at, q["error"], p["error"])
            continue
        if "error" in q:
            c.n += 1
            c.fail(f"{at}: the candidate reports {short(q['error'], 60)} where the reference has feff = {p['feff']}")
            continue
        for key in ("feff", "k_lin", "x_eff"):
            c.number(f"{key} at {at}", q[key], p[key], tols.of(ref, key))
    for sigma, q in by_sigma.items():
        if sigma not in reference_sigmas:
            c.n += 1
            c.fail(f"the candidate has a point at sigma={short(str(q['sigma']), 40)}, which the reference lacks")


def _series(c: _Case, cand: dict, ref: dict, tols: Tolerances) -> None:
    if "error" in ref or "error" in cand:
        c.n += 1
        if ("error" in ref) != ("error" in cand):
            c.fail(f"the reference {'has no series: ' + ref['error'] if 'error' in ref else 'has a series'}, "
                   f"the candidate {'reports ' + short(cand['error'], 60) if 'error' in cand else 'gives one'}")
        else:
            _error_classes(c, "the series", cand["error"], ref["error"])
        return
    tol = tols.of(ref, "coefficient")
    cand_terms = {}
    for t in cand["terms"]:
        same_power = next((p for p in cand_terms if exact_equal(p, t["power"], 0)[0]), None)
        if same_power is not None:
            c.fail(f"the term sigma^({short(t['power'], 40)}) appears more than once in the candidate")
        cand_terms[same_power or t["power"]] = t["coefficient"]
    matched = set()
    for t in ref["terms"]:
        key = next((p for p in cand_terms if exact_equal(p, t["power"], 0)[0]), None)
        if key is None:
            c.n += 1
            c.fail(f"the term sigma^({t['power']}) is missing")
            continue
        matched.add(key)
        c.exact(f"coefficient of sigma^({t['power']})", cand_terms[key], t["coefficient"], tol)
    for p in cand_terms:
        if p not in matched:
            c.n += 1
            c.fail(f"the candidate has a term sigma^({short(p, 40)}) the reference does not")


def _strong(c: _Case, cand: dict, ref: dict, tols: Tolerances) -> None:
    if "error" in ref or "error" in cand:
        c.n += 1
        if ("error" in ref) != ("error" in cand):
            c.fail("the reference and the candidate disagree on whether the limits exist")
        else:
            _error_classes(c, "the limits", cand["error"], ref["error"])
        return
    for key in ("c", "q", "alpha", "b"):
        c.exact(key, cand["values"][key], ref["values"][key], tols.of(ref, key))
    c.n += 1
    if cand["values"]["stiffness_diverges"] != ref["values"]["stiffness_diverges"]:
        c.fail(f"stiffness_diverges = {cand['values']['stiffness_diverges']} is not the reference's "
               f"{ref['values']['stiffness_diverges']}")


#: two unit directions are the same when each component agrees to this
DIRECTION_ATOL = 1e-9


def _lattice(c: _Case, cand: dict, ref: dict, tols: Tolerances) -> None:
    co, ro = cand["outputs"], ref["outputs"]
    c.number("energy", co["energy"], ro["energy"], tols.of(ref, "energy"))
    _k_lin(c, co["k_lin"], ro["k_lin"], tols.of(ref, "k_lin"))
    stresses = _indexed(c, co["local_stress"], lambda s: s["node"], lambda s: f"local_stress at node {s['node']}")
    for s in ro["local_stress"]:
        got = stresses.pop(s["node"], None)
        if got is None:
            c.n += 1
            c.fail(f"local_stress at node {s['node']}: missing from the candidate")
            continue
        for i in range(3):
            for j in range(3):
                c.number(f"local_stress[{i}][{j}] at node {s['node']}", got["stress"][i][j], s["stress"][i][j],
                         tols.of(ref, "local_stress"))
    for node in stresses:
        c.n += 1
        c.fail(f"the candidate has local_stress at node {node}, which the reference does not list")


def _k_lin(c: _Case, cand: list, ref: list, tol: dict) -> None:
    """k_lin per (node, direction): a candidate entry at a reference node but along another direction,
    at a node the reference does not list, or given twice fails, as a missing one does."""
    left = list(cand)
    for k in ref:
        direction = np.asarray(k["direction"], float)
        at_node = [e for e in left if e["node"] == k["node"]]
        same = next((e for e in at_node if np.allclose(np.asarray(e["direction"], float), direction,
                                                        rtol=0, atol=DIRECTION_ATOL)), None)
        if same is not None:
            left.remove(same)
            c.number(f"k_lin at node {k['node']}", same["k"], k["k"], tol)
            continue
        c.n += 1
        if at_node:
            c.fail(f"k_lin at node {k['node']}: the candidate's direction {at_node[0]['direction']} is not the "
                   f"reference's {k['direction']}")
            left.remove(at_node[0])
        else:
            c.fail(f"k_lin at node {k['node']}: missing from the candidate")
    listed = {k["node"] for k in ref}
    for e in left:
        c.n += 1
        c.fail(f"the candidate has k_lin at node {e['node']} along {e['direction']}, which the reference "
               + ("lists once, along another direction" if e["node"] in listed else "does not list"))


_COMPARE = {"feff": _feff, "series": _series, "strong": _strong, "lattice": _lattice}


def check(candidate: dict, reference: dict | None = None, *, rtol: float | None = None,
          atol: float | None = None) -> CheckReport:
    """Compare ``candidate`` with ``reference`` (default: the shipped one), case by case.

    ``rtol`` replaces every case's relative tolerance (for implementations that claim more, or
    less, than float64 accuracy), ``atol`` every absolute one (the local stresses); neither
    touches the other kind. Both documents must be valid (see :func:`~nsim_theory.reference.validate`).
    """
    from .document import load
    reference = load() if reference is None else reference
    for name, value in (("rtol", rtol), ("atol", atol)):
        if value is not None and not value >= 0:
            raise NsimError(f"{name} must be >= 0, got {value}")
    tols = Tolerances(rtol, atol)
    cands = {c["id"]: c for c in candidate["cases"]}
    results = []
    for ref in reference["cases"]:
        cand = cands.pop(ref["id"], None)
        if cand is None:
            results.append(CaseResult(ref["id"], "skip"))
            continue
        c = _Case(ref["id"])
        if cand["kind"] != ref["kind"]:
            c.fail(f"kind {cand['kind']!r} is not the reference's {ref['kind']!r}")
        elif _same_inputs(c, cand, ref):
            _COMPARE[ref["kind"]](c, cand, ref, tols)
        results.append(c.result())
    for cid in cands:
        results.append(CaseResult(cid, "fail", failures=("no such case in the reference",)))
    return CheckReport(tuple(results))
