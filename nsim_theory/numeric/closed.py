"""Closed forms of the whole chain (by inverting single-occurrence expressions, or from
:mod:`nsim_theory.symbolic`), each trusted only where it matches the root route; the ``closed``
route of :mod:`.evaluator` evaluates the one kept."""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
import sympy as sp
from sympy.codegen.cfunctions import log1p as _sp_log1p
from sympy.codegen.rewriting import optimize, optims_c99

from ..errors import NsimError
from ..forms import bounded
from ..laws import X
from ..shape_cache import EXPR, STR, cached_step, dict_of, optional, tuple_of
from .codes import EPS, OK
from .kernels import bind, float64_callable
from .plan import Deferred
from .root import root_route

if TYPE_CHECKING:
    from ..laws import Law
    from .plan import Plan

__all__ = ["SIGMA", "stable_rewrite", "tree_closed_form", "build_closed", "closed_error_vs_mpmath",
           "clear_shape_caches"]

_CLOSED_MATCH = 64 * EPS     # a closed form must match the root route this well where it is used
SIGMA = sp.Symbol("sigma", positive=True)   # the same symbol as nsim_theory.symbolic.SIGMA


def stable_rewrite(e: sp.Expr) -> sp.Expr:
    """acosh(1 + t) -> log1p(t + sqrt(t (t + 2))), then expm1/log1p rewriting."""
    def fix(a):
        t = sp.expand(a.args[0] - 1)
        return _sp_log1p(t + sp.sqrt(t * (t + 2)))
    e = e.replace(lambda z: isinstance(z, sp.acosh), fix)
    return optimize(e, optims_c99)


def _invert_tree(expr: sp.Expr, target: sp.Expr) -> sp.Expr | None:
    """Solve expr(x) = target when x occurs once in expr (a chain of invertible maps)."""
    e, t = expr, target
    for _ in range(50):
        if e == X:
            return t
        if isinstance(e, sp.Add):
            dep = [a for a in e.args if a.has(X)]
            if len(dep) != 1:
                return None
            t = t - sp.Add(*[a for a in e.args if not a.has(X)])
            e = dep[0]
        elif isinstance(e, sp.Mul):
            dep = [a for a in e.args if a.has(X)]
            if len(dep) != 1:
                return None
            c = sp.Mul(*[a for a in e.args if not a.has(X)])
            t, e = t / c, dep[0]
            if c.is_negative:
                return None
        elif isinstance(e, sp.Pow) and not e.exp.has(X):
            t, e = t ** (1 / e.exp), e.base
        elif isinstance(e, sp.exp):
            t, e = sp.log(t), e.args[0]
        elif isinstance(e, sp.log):
            t, e = sp.exp(t), e.args[0]
        elif isinstance(e, sp.cosh):
            t, e = sp.acosh(t), e.args[0]
        elif isinstance(e, sp.sinh):
            t, e = sp.asinh(t), e.args[0]
        else:
            return None
    return None


#: the value of the tree inversion: per chain function (F_eff, k_lin, x_eff) its expression as
#: derived and its stable rewrite in x, or None; and a note
_CLOSED = tuple_of(optional(dict_of(tuple_of(EXPR, EXPR), ("feff", "k_lin", "x_eff"))), STR)


@lru_cache(maxsize=256)
def tree_closed_form(fR: sp.Expr, fL: sp.Expr, params: tuple, signs: tuple) -> tuple[dict | None, str]:
    """A closed form of the chain by inverting single-occurrence expressions (cheap, no solve),
    with the parameters as symbols of their values' signs; compiled as functions of
    (sigma, *params). Returns (forms or None, note)."""
    rep = dict(zip(params, signs))
    back = {v: k for k, v in rep.items() if isinstance(v, sp.Symbol)}
    fRs, fLs = fR.xreplace(rep), fL.xreplace(rep)
    odd = (fRs - fLs.subs(X, -X)) / 2

    def derive():
        gamma = _invert_tree(fRs, SIGMA)
        if gamma is None:
            return None
        k_lin = sp.simplify(sp.diff(fRs, X).subs(X, gamma))
        dodd = sp.diff(odd, X)
        if sp.count_ops(dodd) > 40:
            return None
        for form in (dodd, sp.simplify(dodd.rewrite(sp.cosh))):
            x_eff = _invert_tree(form, k_lin)
            if x_eff is not None:
                break
        else:
            return None
        oddf = sp.simplify(odd.rewrite(sp.sinh)) if odd.has(sp.exp) else odd
        feff = sp.simplify(oddf.subs(X, x_eff))
        exprs = {"feff": feff, "k_lin": k_lin, "x_eff": sp.simplify(x_eff)}
        return {k: (v.xreplace(back), stable_rewrite(v).subs(SIGMA, X).xreplace(back)) for k, v in exprs.items()}

    def compute():
        got = bounded(derive, what="closed form (tree inversion)")
        return (got.value, got.note), got.ok
    exprs, note = cached_step("closed", (fR, fL, params, signs), compute, _CLOSED)
    if exprs is None:
        return None, note
    return {k: (str(text), float64_callable(form, params)) for k, (text, form) in exprs.items()}, note


def build_closed(plan: Plan, symbolic: bool = False) -> None:
    """Closed forms (ours, then the symbolic module's), each trusted where it was checked."""
    law = plan.law
    view = law.numeric_view
    cands: list[tuple[str, dict, dict]] = []
    mine, note = tree_closed_form(view.right, view.left, view.symbols, view.signs)
    if note:
        plan.notes.append(note)
    if mine:
        cands.append(("tree inversion", {k: bind(fn, view.floats) for k, (_, fn) in mine.items()},
                      {k: s for k, (s, _) in mine.items()}))
    if symbolic:
        try:
            from .. import symbolic
            chain = getattr(symbolic, "closed_chain", None) or getattr(symbolic, "closed_form")
            cf = chain(law, seconds=8.0)
            if cf is not None and not isinstance(cf, sp.Basic) and cf.feff is not None and cf.k_lin is not None and cf.x_eff is not None:
                exprs = {"feff": cf.feff, "k_lin": cf.k_lin, "x_eff": cf.x_eff}
                fns = {k: float64_callable(stable_rewrite(e).subs(SIGMA, X)) for k, e in exprs.items()}
                cands.append(("nsim_theory.symbolic.closed_form", fns, {k: str(v) for k, v in exprs.items()}))
        except Exception as exc:
            plan.notes.append(f"closed form (symbolic) failed: {exc}")
    if not cands:
        return
    # the reference: the root route (its kernels were checked against mpmath above)
    top = min(plan.sigma_max, 1e300)
    sg = np.logspace(-14, np.log10(top), 160)
    if math.isfinite(plan.sigma_max):
        sg = sg[sg < plan.sigma_max * (1 - 1e-9)]
    with np.errstate(all="ignore"):
        f_, k_, x_, st, _, _ = root_route(plan, sg, False)
    # a closed form is trusted where it matches the root route to _CLOSED_MATCH (its own error
    # against mpmath is measured when an error estimate first asks for it: Plan.closed_error)
    keep = st == OK
    if keep.sum() < 5:
        return
    sg = sg[keep]
    ref = np.stack([f_[keep], k_[keep], x_[keep]], axis=1)
    tol = _CLOSED_MATCH
    for source, fns, texts in cands:
        try:
            vals = np.stack([fns["feff"](sg.copy()), fns["k_lin"](sg.copy()), fns["x_eff"](sg.copy())], axis=1)
        except Exception:
            continue
        with np.errstate(all="ignore"):
            err = np.max(np.abs(vals - ref) / np.abs(ref), axis=1)
        err = np.where(np.isfinite(err), err, np.inf)
        good = err <= tol
        if not good.any():
            continue
        # the longest run of good grid points
        best, run, start, best_start = 0, 0, 0, 0
        for i, g in enumerate(good):
            run = run + 1 if g else 0
            if run == 1:
                start = i
            if run > best:
                best, best_start = run, start
        if best < 3:
            continue
        i0, i1 = best_start, best_start + best - 1
        lo_t = 0.0 if i0 == 0 else float(sg[i0])
        hi_t = float(sg[i1])   # beyond the checked range the root route takes over
        plan.closed = fns
        plan.closed_source = texts | {"source": source}
        plan.closed_trust = (lo_t, hi_t)
        plan.lazy_closed_error = Deferred(lambda fns=fns, lo=lo_t, hi=hi_t: closed_error_vs_mpmath(law, fns, lo, hi))
        return


def closed_error_vs_mpmath(law: Law, fns: dict, lo: float, hi: float, points: int = 16) -> float:
    """Max relative error of the closed forms against 20-digit mpmath inside [lo, hi]."""
    from ..exact import feff_exact
    worst = EPS
    for s in np.logspace(math.log10(max(lo, 1e-14)), math.log10(hi), points):
        try:
            p = feff_exact(law, float(s), digits=20)
        except NsimError:
            continue
        arr = np.array([s])
        for name, ref in (("feff", p.feff), ("k_lin", p.k_lin), ("x_eff", p.x_eff)):
            ref = float(ref)
            if ref != 0 and math.isfinite(ref):
                worst = max(worst, abs(float(fns[name](arr)[0]) - ref) / abs(ref))
    return worst


def clear_shape_caches() -> None:
    """Forget this module's per-shape cache (the tree-inverted closed forms): a cold start, for benchmarks."""
    tree_closed_form.cache_clear()
