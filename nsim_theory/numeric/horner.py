"""Polynomial evaluation by Horner's rule over arrays: the Taylor blends and the weak series."""

from __future__ import annotations

import numpy as np

__all__ = ["horner"]


def horner(c: np.ndarray, t: np.ndarray) -> np.ndarray:
    """sum_j c[j] t^j elementwise, in the dtype of t (long double in, long double out)."""
    out = np.full_like(t, c[-1])
    for ci in c[-2::-1]:
        out *= t
        out += ci
    return out
