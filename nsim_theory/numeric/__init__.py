"""Fast F_eff over numpy arrays: the vectorised float64 evaluator of the NSIM chain.

    sigma --f^-1--> gamma --f'--> k_lin ~ k_nl --(f~')^-1--> x_eff --f~--> F_eff   (SI Eq. 16)

One entry point, :func:`evaluate`, returns a :class:`FeffArrays` with F_eff, k_lin,
x_eff, a per-point ``status`` (0 = ok, see :data:`STATUS_MESSAGES`) and the ``route``
that produced each point (:data:`ROUTE_NAMES`):

* ``series``  the weak-regime Puiseux series, where sigma is inside its measured radius;
* ``closed``  a closed form of the whole chain, only on the stress interval where it
  matched the root route when the law was prepared;
* ``root``    map by map, the inversions f^-1 and (f~')^-1 by a vectorised safeguarded
  Newton method started from a log-log interpolation table;
* ``edge``    the same in the distance to a finite end of the domain (y = x_max - x),
  where x itself can no longer be resolved (the worm-like chain at large stress);
* ``extended`` the root route redone in extended-range long double for the points
  where float64 overflows (exp(50 x) at sigma ~ 1e306).

Cancellation is removed where it arises, not hidden: k_lin - k0 and k_nl - k0 are never
formed by subtraction; each kernel (f, f' - k0, f~' - k0, f~, and their edge forms) is
chosen among algebraically equal forms (as written, expm1/log1p-rewritten, cancelled,
Horner) and blended with its Taylor polynomial below a switch point, each choice made by
measuring it against mpmath when the law is prepared (once, cached per law).

The package is staged prepare -> plan -> evaluate, each module one job:
:mod:`.preparation` builds, once per law, the :class:`Plan` of :mod:`.plan` (a record of what
the routes read) from :mod:`.kernels` and :mod:`.calibration` (the float64 kernels and their
measurement against mpmath), :mod:`.edge` (edge kernels rewritten without cancellation at the
end), :mod:`.series` (the weak regime near sigma = 0), :mod:`.closed` (closed forms, checked
against the root route) and :mod:`.tables` (Newton's starting points); :mod:`.evaluator` (the
entry point) chooses the route per point and runs it, the ``root`` route being :mod:`.root`
(map by map, near a domain end, in long double) with :mod:`.newton` (the vectorised
inversion); :mod:`.horner` evaluates polynomials; :mod:`.codes` and :mod:`.result` say what a
point's status and route mean, and hold the result type.
"""

from __future__ import annotations

from .codes import (BEYOND_KNL, BEYOND_RANGE, CLOSED, EDGE, EXTENDED, IN_JUMP, LOW_ACCURACY, METHODS, NEGATIVE, NONE,
                    NOT_A_NUMBER, NOT_CONVERGED, NOT_INVERTIBLE, OK, OVERFLOW, ROOT, ROUTE_NAMES, SERIES, SOFTENED,
                    STATUS_MESSAGES, TARGET_RTOL, ZERO)
from .evaluator import evaluate
from .plan import Plan
from .preparation import prepare
from .result import FeffArrays

__all__ = [
    "evaluate", "FeffArrays", "prepare", "Plan",
    "STATUS_MESSAGES", "ROUTE_NAMES", "OK", "NEGATIVE", "BEYOND_RANGE", "SOFTENED", "BEYOND_KNL",
    "NOT_INVERTIBLE", "NOT_CONVERGED", "NOT_A_NUMBER", "OVERFLOW", "LOW_ACCURACY", "IN_JUMP",
    "ZERO", "SERIES", "CLOSED", "ROOT", "EDGE", "EXTENDED", "NONE", "TARGET_RTOL", "METHODS",
]
