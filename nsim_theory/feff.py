"""The top-level F_eff entry point: one call, float64 or mpmath by a keyword."""

from __future__ import annotations

from typing import Any

import numpy as np

from .laws import Law, as_law

__all__ = ["effective_force"]


def effective_force(law: Law | str, sigma: Any, *, digits: int | None = None, **params: float):
    """F_eff(sigma) = f~((f~')^-1(f'(f^-1(sigma)))) (SI Eq. 15).

    ``sigma`` is a number or an array. Without ``digits`` the result is float64 (a float
    for a scalar, an array otherwise) from the vectorised evaluator; with ``digits`` it
    is mpmath at that many significant digits (an ``mpf``, or a list of them). Pass
    stresses as strings (``"1e-6"``) to give them exactly at high precision.

    Raises DomainError / NotInvertibleError / ConvergenceError for points where F_eff
    does not exist; use :func:`nsim_theory.numeric.evaluate` with ``errors="flag"`` to
    get per-point flags instead.
    """
    law = as_law(law, **params)
    if digits is not None:
        from .exact import feff_exact, feff_exact_many
        if np.ndim(sigma) == 0 and not isinstance(sigma, (list, tuple)):
            return feff_exact(law, sigma, digits).feff
        return [p.feff for p in feff_exact_many(law, np.ravel(np.asarray(sigma, dtype=object)), digits)]
    from .numeric import evaluate
    result = evaluate(law, np.asarray(sigma, dtype=float), errors="raise")
    return float(result.feff) if np.ndim(sigma) == 0 else result.feff
