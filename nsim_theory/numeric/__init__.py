"""Fast F_eff over numpy arrays: the vectorised float64 evaluator of the NSIM chain.

    sigma --f^-1--> gamma --f'--> k_lin ~ k_nl --(f~')^-1--> x_eff --f~--> F_eff   (SI Eq. 16)

One entry point, :func:`evaluate`, returns a :class:`FeffArrays` with F_eff, k_lin,
x_eff, a per-point ``status`` (0 = ok, see :data:`STATUS_MESSAGES`) and the ``route``
that produced each point (:data:`ROUTE_NAMES`):

* ``series``  the weak-regime Puiseux series, where sigma is inside its measured radius;
* ``closed``  a closed form of the whole chain, only on the stress interval where it was
  checked against 50-digit mpmath when the law was prepared;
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

The package is split along the routes of the evaluator (each module one job):
:mod:`.evaluator` (the entry point, the choice of route per point), :mod:`.plan` (what is
prepared once per law), :mod:`.kernels` and :mod:`.calibration` (the float64 kernels and their
measurement against mpmath), :mod:`.edge` (edge kernels rewritten without cancellation at the end), :mod:`.series` (the weak regime near sigma = 0), :mod:`.closed`
(closed forms), :mod:`.root` (map by map, near a domain end, in long double) with
:mod:`.newton` (the vectorised inversion), :mod:`.tables` (Newton's starting points),
:mod:`.codes` and :mod:`.result` (what a point's status and route mean, the result type).
"""

from __future__ import annotations

# every name of the former single module, importable from here as before
from .calibration import _KERNEL_SAFETY, _calibrate, _overflows, _reference, _rel_error, _score, _taylor_switch
from .closed import (_CLOSED_MATCH, SIGMA, _build_closed, _closed, _closed_error_vs_mpmath, _invert_tree,
                     _stable_rewrite, _tree_closed_form)
from .codes import (IN_JUMP, BEYOND_KNL, BEYOND_RANGE, CLOSED, EDGE, EPS, EXTENDED, LOW_ACCURACY, METHODS, NEGATIVE, NONE,
                    NOT_A_NUMBER, NOT_CONVERGED, NOT_INVERTIBLE, OK, OVERFLOW, ROOT, ROUTE_NAMES, SERIES, SOFTENED,
                    STATUS_MESSAGES, TARGET_RTOL, ZERO, _STATUS_ERROR)
from .evaluator import _CHUNK, _STRING_LAWS, _as_law_cached, _evaluate_block, _raise_first, _scatter, evaluate
from .kernels import (_bind, _candidates, _edge_exprs, _Kernel, _kernel_exprs, _kernel_forms, _KernelForms,
                      _lambdify, _odd_plus, _rewrites)
from .newton import _newton, _safeguarded
from .plan import _PLANS, _PLANS_LOCK, Plan, _build_plan, prepare
from .result import FeffArrays
from .root import _WIDE, _propagate, _root, _root_typed, _solve_on_pieces
from .series import (WeakSeries, _eval_tau_series, _horner, _lead, _radius, _ratio_at_zero, _scompose, _series,
                     _series_bound, _smul, _spow, _srecip, _srevert, _taylor, _taylor_of, _taylor_program,
                     _weak_series)
from .tables import _build_tables, _make_table, _Table

# ... and the names it had imported, for code that took them from there
import math
import threading
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Callable

import mpmath
import numpy as np
import sympy as sp
from sympy.codegen.cfunctions import log1p as _sp_log1p
from sympy.codegen.rewriting import optimize, optims_c99

from ..domain import NUMPY_MODULES, classical_diff, one_sided
from ..errors import ConvergenceError, DomainError, LawError, NotInvertibleError, NsimError
from ..existence import knl_profile
from ..forms import abstract_numbers, bind_mpmath, bounded, mp_value
from ..laws import Law, X, as_law
from ..shape_cache import cached_step

__all__ = [
    "evaluate", "FeffArrays", "prepare", "Plan",
    "STATUS_MESSAGES", "ROUTE_NAMES", "OK", "NEGATIVE", "BEYOND_RANGE", "SOFTENED", "BEYOND_KNL",
    "NOT_INVERTIBLE", "NOT_CONVERGED", "NOT_A_NUMBER", "OVERFLOW", "LOW_ACCURACY", "IN_JUMP",
    "ZERO", "SERIES", "CLOSED", "ROOT", "EDGE", "EXTENDED", "NONE", "TARGET_RTOL", "METHODS",
]
