"""Derivatives that stay functions, and the namespace numpy callables of an expression run in.

A leaf of the package (it imports only :mod:`.parsing`): :mod:`.domain`, :mod:`.forms`,
:mod:`.laws` and the numeric side all take their derivatives and their numpy ``lambdify``
modules from here.
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from .parsing import X

__all__ = ["NUMPY_MODULES", "classical_diff"]


def classical_diff(expr: sp.Expr, n: int = 1) -> sp.Expr:
    """The n-th derivative of expr as a function: DiracDelta terms dropped.

    The derivative of Abs, sign or Heaviside has a DiracDelta at the kink, which no
    numeric module can evaluate (lambdify leaves it undefined: a NameError). Off the
    kink it is 0, and at the kink the classical derivative does not exist, so the
    function that numerics need is the derivative with those terms removed.
    """
    d = sp.diff(expr, X, n)
    if d.has(sp.DiracDelta):
        d = d.replace(lambda e: isinstance(e, sp.DiracDelta), lambda e: sp.S.Zero)
    return d


def _lambertw_real(z, k=0):
    """LambertW for numpy: the real branch value (NaN where it is complex)."""
    from scipy.special import lambertw
    w = lambertw(np.asarray(z, dtype=float), int(k))
    return np.where(np.abs(w.imag) <= 1e-14 * (1 + np.abs(w.real)), w.real, np.nan)


#: ``modules=`` for a numpy lambdify: numpy plus the whitelisted functions numpy lacks
NUMPY_MODULES = [{"LambertW": _lambertw_real}, "numpy"]
