"""Compare a candidate document (another implementation's outputs) with the reference, case by case.

Inputs (law, stresses, network, boundary) must be the reference's; outputs are compared
with each case's tolerance: a value passes when |candidate - reference| <= max(abs,
rel * |reference|). Exact strings (series coefficients, strong-regime limits) must be
equal as sympy expressions, or as numbers to the case's ``rel``. Candidate strings are
parsed with the project's whitelisting parser, never ``eval``-ed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mpmath
import numpy as np

from ..errors import NsimError

__all__ = ["CaseResult", "CheckReport", "check"]


@dataclass(frozen=True)
class CaseResult:
    """The verdict on one reference case."""

    id: str
    status: str                       # "pass", "fail" or "skip" (not in the candidate)
    compared: int = 0                 # values compared
    error: float | None = None        # the worst error relative to |reference| (None: not numeric)
    tolerance: float | None = None    # the relative tolerance at that value
    where: str = ""                   # which value the worst error is at
    failures: tuple[str, ...] = ()    # one line per failing value

    def line(self) -> str:
        if self.status == "skip":
            return f"SKIP {self.id}: not in the candidate file"
        if self.status == "fail":
            more = f" (and {len(self.failures) - 1} more of {self.compared} values)" if len(self.failures) > 1 else ""
            return f"FAIL {self.id}: {self.failures[0]}{more}"
        worst = (f"max error {self.error:.2e} at {self.where} (tolerance {self.tolerance:.0e})"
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
        self.worst: tuple[float, float, str] | None = None   # (error/allowed, rel error, where)
        self.tol_at_worst: float | None = None

    def fail(self, text: str) -> None:
        self.failures.append(text)

    def number(self, where: str, cand, ref, tol: dict) -> None:
        self.n += 1
        with mpmath.workdps(50):
            try:
                c = mpmath.mpf(str(cand)) if not isinstance(cand, bool) else None
            except (ValueError, TypeError):
                c = None
            if c is None or not mpmath.isfinite(c):
                self.fail(f"{where}: {cand!r} is not a finite number")
                return
            r = mpmath.mpf(str(ref))
            diff = abs(c - r)
            allowed = max(mpmath.mpf(tol.get("abs", 0)), mpmath.mpf(tol.get("rel", 0)) * abs(r))
            rel = float(diff / abs(r)) if r != 0 else float(diff)
            rel_tol = float(allowed / abs(r)) if r != 0 else float(allowed)
        if diff > allowed:
            self.fail(f"{where} = {cand} differs from the reference {ref}: error {rel:.2e} "
                      f"{'(relative)' if r != 0 else '(absolute)'} > tolerance {rel_tol:.0e}")
        score = float(diff / allowed) if allowed > 0 else (0.0 if diff == 0 else float("inf"))
        if self.worst is None or score > self.worst[0]:
            self.worst, self.tol_at_worst = (score, rel, where), rel_tol

    def exact(self, where: str, cand, ref, tol: dict) -> None:
        self.n += 1
        ok, rel = _exact_equal(str(cand), str(ref), tol.get("rel", 0.0))
        if not ok:
            extra = f" (relative difference {rel:.2e} > {tol.get('rel', 0):.0e})" if rel is not None else ""
            self.fail(f"{where} = {cand} is not the reference {ref}{extra}")

    def result(self) -> CaseResult:
        if self.failures:
            return CaseResult(self.cid, "fail", self.n, failures=tuple(self.failures))
        if self.worst is None:
            return CaseResult(self.cid, "pass", self.n)
        return CaseResult(self.cid, "pass", self.n, self.worst[1], self.tol_at_worst, self.worst[2])


def _parse(text: str):
    from ..parsing import parse_law_expression
    return parse_law_expression(text)


def _exact_equal(a: str, b: str, rel: float) -> tuple[bool, float | None]:
    """Whether two exact strings are the same value: as text, as sympy expressions, or as numbers."""
    import sympy as sp
    if a.strip() == b.strip():
        return True, 0.0
    if "nan" in (a.strip(), b.strip()):
        return False, None
    try:
        ea, eb = _parse(a), _parse(b)
    except NsimError:
        return False, None
    try:
        if sp.simplify(ea - eb) == 0:
            return True, 0.0
    except Exception:  # sympy can fail on exotic input; fall through to numbers
        pass
    if ea.is_number and eb.is_number:
        with mpmath.workdps(45):
            va, vb = (mpmath.mpmathify(complex(0)) + mpmath.mpc(str(sp.re(sp.N(e, 45))), str(sp.im(sp.N(e, 45))))
                      for e in (ea, eb))
            d = float(abs(va - vb) / abs(vb)) if vb != 0 else float(abs(va))
        return d <= rel, d
    return False, None


def _same_inputs(c: _Case, cand: dict, ref: dict) -> bool:
    """The law (and for lattice cases, network and boundary) must be the reference's."""
    lc, lr = cand.get("law", {}), ref.get("law", {})
    if lc.get("expression") != lr.get("expression"):
        ok, _ = _exact_equal(str(lc.get("expression")), str(lr.get("expression")), 0.0)
        if not ok:
            c.fail(f"law.expression {lc.get('expression')!r} is not the reference's {lr.get('expression')!r}")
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


def _tol(ref: dict, key: str, rtol: float | None) -> dict:
    tol = dict(ref["tolerance"].get(key, {}))
    if rtol is not None:
        tol = {"rel": rtol} if not tol.get("exact") else {**tol, "rel": rtol}
    return tol


def _feff(c: _Case, cand: dict, ref: dict, rtol) -> None:
    by_sigma = {}
    for p in cand["points"]:
        by_sigma[float(p["sigma"])] = p
    for p in ref["points"]:
        q = by_sigma.get(float(p["sigma"]))
        at = f"sigma={p['sigma']}"
        if q is None:
            c.fail(f"{at}: missing from the candidate")
            continue
        if "error" in p:
            c.n += 1
            if "error" not in q:
                c.fail(f"{at}: F_eff does not exist here (reference: {p['error']}) but the candidate gives "
                       f"feff = {q.get('feff')}")
            continue
        if "error" in q:
            c.n += 1
            c.fail(f"{at}: the candidate reports {q['error']} where the reference has feff = {p['feff']}")
            continue
        for key in ("feff", "k_lin", "x_eff"):
            c.number(f"{key} at {at}", q[key], p[key], _tol(ref, key, rtol))


def _series(c: _Case, cand: dict, ref: dict, rtol) -> None:
    if "error" in ref or "error" in cand:
        c.n += 1
        if ("error" in ref) != ("error" in cand):
            c.fail(f"the reference {'has no series: ' + ref['error'] if 'error' in ref else 'has a series'}, "
                   f"the candidate {'reports ' + cand['error'] if 'error' in cand else 'gives one'}")
        return
    tol = _tol(ref, "coefficient", rtol)
    cand_terms = {}
    for t in cand["terms"]:
        ok_power = next((p for p in cand_terms if _exact_equal(p, t["power"], 0)[0]), None)
        cand_terms[ok_power or t["power"]] = t["coefficient"]
    matched = set()
    for t in ref["terms"]:
        key = next((p for p in cand_terms if _exact_equal(p, t["power"], 0)[0]), None)
        if key is None:
            c.n += 1
            c.fail(f"the term sigma^({t['power']}) is missing")
            continue
        matched.add(key)
        c.exact(f"coefficient of sigma^({t['power']})", cand_terms[key], t["coefficient"], tol)
    for p in cand_terms:
        if p not in matched:
            c.n += 1
            c.fail(f"the candidate has a term sigma^({p}) the reference does not")


def _strong(c: _Case, cand: dict, ref: dict, rtol) -> None:
    if "error" in ref or "error" in cand:
        c.n += 1
        if ("error" in ref) != ("error" in cand):
            c.fail("the reference and the candidate disagree on whether the limits exist")
        return
    for key in ("c", "q", "alpha", "b"):
        c.exact(key, cand["values"][key], ref["values"][key], _tol(ref, key, rtol))
    c.n += 1
    if cand["values"]["stiffness_diverges"] != ref["values"]["stiffness_diverges"]:
        c.fail(f"stiffness_diverges = {cand['values']['stiffness_diverges']} is not the reference's "
               f"{ref['values']['stiffness_diverges']}")


def _lattice(c: _Case, cand: dict, ref: dict, rtol) -> None:
    co, ro = cand["outputs"], ref["outputs"]
    c.number("energy", co["energy"], ro["energy"], _tol(ref, "energy", rtol))
    ks = {(k["node"], tuple(np.round(k["direction"], 12))): k["k"] for k in co["k_lin"]}
    for k in ro["k_lin"]:
        got = ks.get((k["node"], tuple(np.round(k["direction"], 12))))
        if got is None:
            c.n += 1
            c.fail(f"k_lin at node {k['node']}: missing from the candidate")
            continue
        c.number(f"k_lin at node {k['node']}", got, k["k"], _tol(ref, "k_lin", rtol))
    stresses = {s["node"]: s["stress"] for s in co["local_stress"]}
    for s in ro["local_stress"]:
        got = stresses.get(s["node"])
        if got is None:
            c.n += 1
            c.fail(f"local_stress at node {s['node']}: missing from the candidate")
            continue
        for i in range(3):
            for j in range(3):
                c.number(f"local_stress[{i}][{j}] at node {s['node']}", got[i][j], s["stress"][i][j],
                         _tol(ref, "local_stress", rtol))


_COMPARE = {"feff": _feff, "series": _series, "strong": _strong, "lattice": _lattice}


def check(candidate: dict, reference: dict | None = None, *, rtol: float | None = None) -> CheckReport:
    """Compare ``candidate`` with ``reference`` (default: the shipped one), case by case.

    ``rtol`` replaces every case's relative tolerance (for implementations that claim
    more, or less, than float64 accuracy). Both documents must be valid (see
    :func:`~nsim_theory.reference.validate`).
    """
    from .document import load
    reference = load() if reference is None else reference
    if rtol is not None and not rtol >= 0:
        raise NsimError(f"rtol must be >= 0, got {rtol}")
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
            _COMPARE[ref["kind"]](c, cand, ref, rtol)
        results.append(c.result())
    for cid in cands:
        results.append(CaseResult(cid, "fail", failures=("no such case in the reference",)))
    return CheckReport(tuple(results))
