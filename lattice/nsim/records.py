"""Numbers for the JSON records of the NSIM results: a non-finite value becomes None (JSON has no
NaN or infinity).

Package-internal: the sibling modules import these by module name; the package does not re-export
them (``__all__`` is empty).
"""

from __future__ import annotations

import numpy as np

__all__: list[str] = []


def json_floats(a) -> list:
    """``a`` as a list of floats, None where not finite."""
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, dtype=float)]


def json_float(v) -> float | None:
    """``v`` as a float, None where not finite."""
    return float(v) if np.isfinite(v) else None
