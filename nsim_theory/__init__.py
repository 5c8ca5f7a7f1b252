"""nsim_theory: the 1D theory of Nonlinear Stress Inference Microscopy (SI §4), for any law.

Top-level API: :class:`Law` (one force-extension law for the symbolic, exact and fast
sides) and :func:`effective_force` (F_eff(sigma), float64 or mpmath).
"""

from .errors import (ConvergenceError, DataError, DomainError, LawError, NotInvertibleError,
                     NotMonotonicError, NsimError, ParseError)
from .laws import Law, X, as_law
from .catalog import CATALOG
from .feff import effective_force

__all__ = [
    "Law", "X", "as_law", "CATALOG", "effective_force",
    "NsimError", "LawError", "ParseError", "NotMonotonicError", "DomainError",
    "NotInvertibleError", "ConvergenceError", "DataError",
]
__version__ = "0.1.0"
