"""The steps :func:`lattice.solve.minimize` takes: the inexact Newton forcing term, the trust-region
Newton step on the true Hessian, the line search (with extrapolation) along a PSD Newton direction,
and the one-node-at-a-time relaxation off a saddle where Newton stalls.

Each step evaluates the energy through the ``evaluate`` it is given (the minimiser's, which
times it) and judges a step by the energy while its change is resolvable in float64
(:func:`energy_noise`), by the gradient norm below that.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..network import Evaluation
from .linalg import steihaug

__all__ = ["RESOLVABLE_FACTOR", "row_norm_max", "dot_flat", "energy_noise", "forcing_term", "LineSearchFailed",
           "line_search", "TrustOutcome", "trust_region_step", "relax_nodes"]

# forcing terms (Eisenstat-Walker, choice 2): eta = _EW_GAMMA (|g| / |g_prev|)^2, safeguarded by
# _EW_GAMMA eta_prev^2 while that exceeds _EW_SAFEGUARD, clipped to [_ETA_MIN, _ETA_MAX], never
# below _ETA_TOL_FRACTION tol / residual (no tighter than the tolerance needs) and at most
# _ETA_LOCAL where only the per-node test is unmet. _ETA_MAX is also the first term: smaller
# first terms cost more CG for the same Newton iterations.
_EW_GAMMA, _EW_SAFEGUARD = 0.9, 0.1
_ETA_MIN, _ETA_MAX = 1e-10, 0.1
_ETA_TOL_FRACTION = 0.1
_ETA_LOCAL = 1e-3

#: ulps of the largest energy term that the rounding of the summed energy may reach
_NOISE_ULPS = 64
#: an energy change is resolvable (decides a step) above this multiple of :func:`energy_noise`
RESOLVABLE_FACTOR = 1e3
#: below resolution, a step may raise the energy by this multiple of the noise (it is rounding)
_NOISE_SLACK = 2

# trust region: a step is accepted when actual / predicted decrease exceeds _RHO_ACCEPT; the
# radius shrinks to _SHRINK times the step below _RHO_SHRINK and grows to _GROW times it above
# _RHO_GROW (for a step that reached the boundary); it gives up below _MIN_RADIUS times the
# M-norm of the predicted first-order decrease
_RHO_ACCEPT, _RHO_SHRINK, _RHO_GROW = 1e-4, 0.25, 0.75
_SHRINK, _GROW = 0.25, 2.0
_MIN_RADIUS = 1e-12

# line search: sufficient decrease (Armijo on the energy, and on the gradient norm below
# resolution), the number of trials, the smallest step, the shortest step the tension cap asks
# for, and the factor that cuts a step whose energy is not finite
_SUFFICIENT_DECREASE = 1e-4
_LINE_SEARCH_TRIES = 40
_MIN_ALPHA = 1e-12
_TENSION_MIN_ALPHA = 0.125
_NONFINITE_BACKTRACK = 0.25
#: extrapolation stops where the slope at the full step is above this fraction of the initial slope
_NEAR_LINE_MINIMUM = 0.2

#: scipy trust-exact options of one node's relaxation (a displacement cap of a quarter bond)
_NODE_TRUST_OPTIONS = {"gtol": 1e-14, "maxiter": 200, "initial_trust_radius": 1e-3, "max_trust_radius": 0.25}


def row_norm_max(g: np.ndarray) -> float:
    """The largest row norm of an ``(n, 3)`` array (0 for none)."""
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", g, g)))) if g.size else 0.0


def dot_flat(a: np.ndarray, b: np.ndarray) -> float:
    """``a . b`` by a numpy reduction (not BLAS)."""
    return float(np.multiply(a, b).sum())


def energy_noise(ev: Evaluation) -> float:
    """Float64 rounding of the summed energy: below ~:data:`RESOLVABLE_FACTOR` times this an energy
    change is noise."""
    return _NOISE_ULPS * np.finfo(float).eps * max(ev.energy_scale, abs(ev.energy))


def forcing_term(gnorm: float, gnorm_prev: float | None, eta_prev: float, res: float, tol: float) -> float:
    """The relative CG tolerance of a Newton iteration (Eisenstat-Walker, choice 2) from the
    gradient norms of this and the last iteration (``None``: the first) and the last term; not
    below what the tolerance ``tol`` needs at the largest free-node force ``res``."""
    if gnorm_prev is None:
        eta = _ETA_MAX
    else:
        eta = _EW_GAMMA * (gnorm / gnorm_prev) ** 2
        if _EW_GAMMA * eta_prev ** 2 > _EW_SAFEGUARD:
            eta = max(eta, _EW_GAMMA * eta_prev ** 2)
    eta = float(np.clip(eta, _ETA_MIN, _ETA_MAX))
    eta = max(eta, min(_ETA_MAX, _ETA_TOL_FRACTION * tol / max(res, 1e-300)))
    if res <= tol:          # only the local criterion is unmet: solve tighter
        eta = min(eta, _ETA_LOCAL)
    return eta


# ----------------------------------------------------------------------------- trust region
@dataclass
class TrustOutcome:
    """What :func:`trust_region_step` found."""

    accepted: tuple | None          # (step scale, evaluation, positions) or None: no step found
    radius: float
    resolvable: bool
    cg_iterations: int
    cg_status: str
    evaluate_s: float               # seconds spent in ``evaluate`` (not CG time)


def trust_region_step(evaluate, h, prec, x, free, ev, gflat, gnorm, radius, eta, budget, max_step,
                      max_tries: int = 30) -> TrustOutcome:
    """One trust-region Newton iteration on the (possibly indefinite) true Hessian ``h``.

    The step minimises the quadratic model within ``radius`` (Steihaug-CG, the trust region
    measured in the norm of the AMG preconditioner of the PSD Hessian, i.e. roughly the
    elastic energy norm); it is accepted by the ratio of actual to predicted energy
    decrease while the energy change is resolvable in float64, by a decrease of the
    gradient norm below that. A rejected step shrinks the radius and is re-solved on the
    same matrix. Negative curvature is followed to the boundary: this is what lets a
    buckling network snap through instead of stalling on a saddle. A preconditioner that is
    not positive definite raises ``ValueError`` (from :func:`lattice.solve.steihaug`).
    """
    cg_its, status, t_eval = 0, "converged", 0.0
    noise = energy_noise(ev)
    full = np.zeros_like(x)
    for _ in range(max_tries):
        s, info = steihaug(h, -gflat, prec.apply, radius, rtol=eta, maxiter=budget)
        cg_its += info.iterations
        status = info.status
        norm = info.norm
        if not np.all(np.isfinite(s)):
            radius = _SHRINK * (norm if np.isfinite(norm) else 1.0)
            continue
        step = s.reshape(-1, 3)
        longest = row_norm_max(step)
        if longest > max_step:          # the node-displacement cap shortens the step itself
            s = s * (max_step / longest)
            norm *= max_step / longest
        hs = h @ s
        pred = dot_flat(gflat, s) + 0.5 * dot_flat(s, hs)
        full[free] = s.reshape(-1, 3)
        xt = x + full
        t0 = time.perf_counter()
        evt = evaluate(xt)
        t_eval += time.perf_counter() - t0
        boundary = info.status in ("boundary", "negative_curvature") or not np.isfinite(radius)
        if not np.isfinite(evt.energy):
            radius = _SHRINK * norm
            continue
        resolvable = -pred > RESOLVABLE_FACTOR * noise
        if resolvable:
            rho = (evt.energy - ev.energy) / pred if pred < 0 else -1.0
            ok = rho > _RHO_ACCEPT
        else:
            gt = evt.gradient[free].ravel()
            gn = float(np.sqrt(np.multiply(gt, gt).sum()))
            ok = evt.energy - ev.energy <= _NOISE_SLACK * noise and gn < gnorm
            rho = 1.0 if ok else 0.0
        if rho < _RHO_SHRINK:
            radius = _SHRINK * norm
        elif rho > _RHO_GROW and boundary and np.isfinite(radius):
            radius = max(radius, _GROW * norm)
        if ok:
            return TrustOutcome((1.0, evt, xt), radius, resolvable, cg_its, status, t_eval)
        if radius <= _MIN_RADIUS * max(np.sqrt(max(-dot_flat(gflat, s), 0.0)), 1e-300):
            break
    return TrustOutcome(None, radius, True, cg_its, status, t_eval)


# ----------------------------------------------------------------------------- line search
class LineSearchFailed(Exception):
    """No step along the Newton direction lowers the energy (or, below resolution, the gradient)."""


def _extrapolate(evaluate, x, free, step, ev0, descent, ev1, x1, max_alpha):
    """After a full step was accepted, try longer ones while the energy keeps falling.

    Exponential springs relaxing from an overstretched state make Newton creep (each
    step shortens a spring by about 1/mu); doubling the step along the same direction
    costs one energy evaluation and often saves a Newton iteration.
    """
    best = (1.0, ev1, x1)
    g1 = ev1.gradient[free].ravel()
    if float(np.multiply(g1, step.ravel()).sum()) > _NEAR_LINE_MINIMUM * descent:   # already near the 1D minimum
        return best
    alpha = 2.0
    full = np.zeros_like(x)
    while alpha <= max_alpha:
        full[free] = alpha * step
        xt = x + full
        evt = evaluate(xt)
        if not (np.isfinite(evt.energy) and evt.energy < best[1].energy):
            break
        best = (alpha, evt, xt)
        alpha *= 2.0
    return best


def line_search(evaluate, x, free, step, ev0: Evaluation, descent: float, gnorm0: float,
                max_alpha: float = 1.0, tension_cap: float = np.inf):
    """Backtracking on the energy where its change is resolvable, on |gradient| below that.

    Returns ``(step scale, evaluation, positions)``; a full step is extrapolated up to
    ``max_alpha`` while the energy falls. A step that multiplies the largest tension by more
    than ``tension_cap`` is shortened (the linear model overshoots exponential springs).
    Raises :class:`LineSearchFailed`.
    """
    noise = energy_noise(ev0)
    alpha = 1.0
    capped = None       # the first acceptable step that broke the tension cap
    full = np.zeros_like(x)
    for _ in range(_LINE_SEARCH_TRIES):
        full[free] = alpha * step
        xt = x + full
        evt = evaluate(xt)
        if np.isfinite(evt.energy):
            pred = alpha * descent
            de = evt.energy - ev0.energy
            gt = evt.gradient[free].ravel()
            gn = float(np.sqrt(np.multiply(gt, gt).sum()))
            if -pred > RESOLVABLE_FACTOR * noise:
                if de <= _SUFFICIENT_DECREASE * pred and tension_cap < np.inf and \
                        evt.max_bond_force > tension_cap * max(ev0.max_bond_force, 1e-300):
                    # acceptable, but it multiplies the largest tension: the linear model
                    # overshoots an exponential spring; try shorter steps down to 1/8
                    if capped is None:
                        capped = (alpha, evt, xt)
                    if alpha > _TENSION_MIN_ALPHA:
                        alpha *= 0.5
                        continue
                    alpha, evt, xt = capped
                if de <= _SUFFICIENT_DECREASE * pred:
                    if alpha == 1.0 and max_alpha > 1.0:
                        return _extrapolate(evaluate, x, free, step, ev0, descent, evt, xt, max_alpha)
                    return alpha, evt, xt
                # quadratic interpolation of phi(alpha), safeguarded
                denom = 2.0 * (de - pred)
                new = -descent * alpha * alpha / denom if denom > 0 else 0.5 * alpha
                alpha = float(np.clip(new, 0.1 * alpha, 0.5 * alpha))
            else:
                if de <= _NOISE_SLACK * noise and gn <= (1 - _SUFFICIENT_DECREASE * alpha) * gnorm0:
                    return alpha, evt, xt
                alpha *= 0.5
        else:
            alpha *= _NONFINITE_BACKTRACK
        if alpha < _MIN_ALPHA:
            break
    raise LineSearchFailed("no step along the Newton direction lowers the energy or the gradient")


# ----------------------------------------------------------------------------- node relaxation
def relax_nodes(energy, x: np.ndarray, nodes: np.ndarray, external) -> tuple[np.ndarray, int]:
    """Move each of ``nodes`` alone, its neighbours held (nonlinear Gauss-Seidel), to a minimum
    of its own bonds' energy, by scipy's trust-region method on the exact 3x3 Hessian, which
    leaves a saddle along negative curvature. Why: a node held by nearly slack compressed
    bonds (tensions ~ -1 beside 1e6 in a strained box) can sit on a saddle that the global
    trust region, measured in a norm dominated by the stiff bonds and judged by an energy
    whose changes are float64 noise there, cannot leave. A move is kept only if it lowers
    the node's own energy; returns the new positions and how many nodes moved."""
    from scipy.optimize import minimize as scipy_minimize
    x = np.array(x, dtype=float)
    moved = 0
    for node in np.asarray(nodes, dtype=int):
        local = energy.node_energy(x, int(node), external)
        e0 = local(x[node])[0]
        with np.errstate(all="ignore"):
            out = scipy_minimize(lambda y: local(y)[0], x[node], jac=lambda y: local(y)[1],
                                 hess=lambda y: local(y)[2], method="trust-exact",
                                 options=dict(_NODE_TRUST_OPTIONS))
        if np.all(np.isfinite(out.x)) and local(out.x)[0] < e0:
            x[node] = out.x
            moved += 1
    return x, moved
