"""Robust load paths: reach a new load from a converged state without giving up at the first failure.

A quasi-static series (a probe force growing along a force-displacement curve, a prestrain growing
along SI Fig. 6's series) solves one minimisation per load, each starting from the previous
equilibrium. A step can fail where the load is perfectly reachable: Newton from a state far from the
new minimum wanders (R = 16: ``F = 2.15e4`` fails from the ``1e4`` state, yet converges in 36
iterations from rest). :func:`robust_step` tries, in order:

1. ``"direct"``: one minimisation from the previous state (mapped to the new load by ``guess``);
2. ``"substeps"``: :func:`lattice.solve.continuation` from the previous state, the increment
   halved on each failure (floor ``min_fraction`` of it, a secant predictor once two sub-steps
   converged);
3. ``"rest"``: the same continuation from the rest state (load ``rest_load``).

The landscape is non-convex: different paths can reach different minima. The path taken is
recorded, and ``cross_check`` (on a step that needed a retry, or on every step) also runs the path
not taken from rest, so a caller can say when two paths disagree.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from nsim_theory.errors import DomainError

from .loadsteps import continuation
from .newton import minimize
from .results import MinimizeResult

__all__ = ["PathStep", "robust_step", "affine_step", "PATHS"]

#: the paths in the order :func:`robust_step` tries them ("failed": none converged)
PATHS = ("direct", "substeps", "rest", "failed")

Problem = Callable[[float], tuple[np.ndarray, "np.ndarray | None"]]


@dataclass(frozen=True, repr=False)
class PathStep:
    """One load reached (or not) by :func:`robust_step`."""

    load: float
    success: bool
    path: str                       # one of PATHS
    result: MinimizeResult          # the converged minimisation (or the last attempt)
    attempts: tuple                 # per attempt: {"path", "success", "iterations", "wall_s", "message"}
    wall_s: float
    #: the other path's minimum when ``cross_check`` ran it and it converged (else None)
    alternate: MinimizeResult | None = None

    @property
    def positions(self) -> np.ndarray:
        return self.result.positions

    @property
    def iterations(self) -> int:
        """Newton iterations over every attempt (cross-check excluded)."""
        return int(sum(a["iterations"] for a in self.attempts))

    def __repr__(self) -> str:
        return (f"PathStep(load={self.load:.4g}, success={self.success}, path={self.path!r}, "
                f"attempts={len(self.attempts)}, iterations={self.iterations}, wall_s={self.wall_s:.2f})")


def robust_step(energy, fixed: np.ndarray, problem: Problem, load: float, *, start: np.ndarray,
                load_from: float, rest: np.ndarray | None = None, rest_load: float = 0.0,
                guess: Callable[[np.ndarray, float, float], np.ndarray] | None = None,
                rtol: float = 1e-8, atol: float | Callable[[float], float] = 1e-12, max_iter: int = 100,
                min_fraction: float = 1.0 / 64, cross_check: bool | str = False,
                paths: tuple = ("direct", "substeps", "rest"), **minimize_options) -> PathStep:
    """Minimise at ``load``, starting from ``start`` (converged at ``load_from``).

    Parameters
    ----------
    energy
        The energy (a :class:`~lattice.network.SpringEnergy` or anything :func:`minimize` takes).
    fixed
        Boolean mask of prescribed nodes.
    problem
        ``problem(s) -> (positions, external)`` at load ``s``: the prescribed rows of ``positions``
        are the boundary at ``s`` (its free rows are not used); ``external`` the ``(N, 3)`` external
        forces or ``None``.
    start, load_from
        The converged state to continue from and its load.
    rest, rest_load
        The rest state and its load for the last retry (default: no retry from rest).
    guess
        ``guess(state, s_from, s_to)`` maps a state converged at ``s_from`` to a first guess at
        ``s_to`` (default: keep its free rows, prescribed rows from ``problem(s_to)``).
    rtol, atol
        Convergence of each minimisation (``atol`` may be a function of the load).
    max_iter
        Newton iterations allowed for the direct attempt and for each sub-step.
    min_fraction
        The smallest sub-step, as a fraction of the increment being retried.
    cross_check
        ``True`` (or ``"retries"``): when the step needed a retry, also run the path not taken from
        ``rest`` so that :attr:`PathStep.alternate` holds a second minimum to compare; ``"all"``:
        also after a direct step (the ramp from rest); ``False``: never.
    paths
        The attempts to make, in this order (a caller that already saw the direct attempt
        fail passes ``("substeps", "rest")``).
    """
    if not paths or any(p not in PATHS[:3] for p in paths):
        raise DomainError(f"paths must be a non-empty tuple of {PATHS[:3]}, got {paths!r}")
    if cross_check not in (True, False, "retries", "all"):
        raise DomainError(f"cross_check must be True, False, 'retries' or 'all', got {cross_check!r}")
    if not 0.0 < min_fraction <= 0.5:
        raise DomainError(f"min_fraction must lie in (0, 0.5], got {min_fraction!r}")
    t0 = time.perf_counter()
    fixed = np.asarray(fixed, dtype=bool)

    def tol(s: float) -> float:
        return float(atol(s)) if callable(atol) else float(atol)

    def mapped(state, s_from, s_to):
        prescribed = np.asarray(problem(s_to)[0], dtype=float)
        out = np.array(state if guess is None else guess(state, s_from, s_to), dtype=float)
        out[fixed] = prescribed[fixed]
        return out

    attempts: list[dict] = []

    def record(path: str, res, wall: float):
        attempts.append({"path": path, "success": bool(res.success), "iterations": int(res.iterations),
                         "wall_s": round(wall, 3), "message": res.message})

    def ramp(origin: np.ndarray, s0: float, steps: int):
        """continuation from ``origin`` (converged at ``s0``) to ``load``, linear in the load."""
        def target(u: float) -> np.ndarray:
            return mapped(origin, s0, s0 + u * (load - s0))

        def external(u: float):
            return problem(s0 + u * (load - s0))[1]

        has_ext = problem(load)[1] is not None
        return continuation(energy, target, fixed, steps=steps, rtol=rtol, atol=tol(load),
                            path_rtol=max(rtol, 1e-5), max_iter_step=max_iter, min_step=min_fraction,
                            external=external if has_ext else None, **minimize_options)

    def done(path: str, res, alternate=None) -> PathStep:
        return PathStep(float(load), bool(res.success), path if res.success else "failed", res,
                        tuple(attempts), time.perf_counter() - t0, alternate)

    rest_differs = rest is not None and not (load_from == rest_load and np.array_equal(start, rest))
    last = None
    # 1. direct, from the previous state
    if "direct" in paths:
        t1 = time.perf_counter()
        ext = problem(load)[1]
        res = minimize(energy, mapped(start, load_from, load), fixed, external=ext, rtol=rtol, atol=tol(load),
                       max_iter=max_iter, **minimize_options)
        record("direct", res, time.perf_counter() - t1)
        if res.success:
            alt = None
            if cross_check == "all" and rest_differs:
                rres = ramp(rest, rest_load, 1)
                alt = rres.result if rres.success else None
            return done("direct", res, alt)
        last = res
    # 2. halved increments from the previous state
    if "substeps" in paths:
        t1 = time.perf_counter()
        cres = ramp(start, load_from, 2)
        record("substeps", cres, time.perf_counter() - t1)
        if cres.success:
            alt = None
            if cross_check and rest_differs:          # True, "retries" or "all"
                rres = ramp(rest, rest_load, 1)
                alt = rres.result if rres.success else None
            return done("substeps", cres.result, alt)
        last = cres.result
    # 3. from rest (unless the previous state was the rest state)
    if "rest" in paths and rest_differs:
        t1 = time.perf_counter()
        rres = ramp(rest, rest_load, 1)
        record("rest", rres, time.perf_counter() - t1)
        if rres.success:
            return done("rest", rres.result)
        last = rres.result
    if last is None:
        raise DomainError(f"none of the paths {paths!r} could run (the 'rest' path needs a rest state "
                          "other than the start)")
    return done("failed", last)


def affine_step(energy, fixed: np.ndarray, deformation: Callable[[float], np.ndarray], load: float, *,
                start: np.ndarray | None = None, load_from: float = 0.0, rtol: float = 1e-8,
                **options) -> PathStep:
    """:func:`robust_step` for a boundary held at an affine map ``deformation(s)`` (3x3, the
    identity at ``s = 0``) of the reference positions, as in the homogeneous-prestrain series.

    First guesses map the previous equilibrium affinely to the new boundary; the rest state is
    the reference at load 0. ``start`` defaults to the reference (``load_from`` 0).
    """
    ref = np.asarray(energy.network.positions, dtype=float)

    def problem(s: float):
        return ref @ np.asarray(deformation(s), dtype=float).T, None

    def guess(state, s0, s1):
        return np.asarray(state) @ np.linalg.inv(np.asarray(deformation(s0), float)).T @ \
            np.asarray(deformation(s1), float).T

    start = ref if start is None else start
    return robust_step(energy, fixed, problem, load, start=start, load_from=load_from, rest=ref, rest_load=0.0,
                       guess=guess, rtol=rtol, **options)
