"""The result of :func:`nsim_theory.numeric.evaluate`: values with a status and a route per point."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .codes import LOW_ACCURACY, OK, ROUTE_NAMES, STATUS_MESSAGES

__all__ = ["FeffArrays"]


@dataclass(frozen=True, repr=False)
class FeffArrays:
    """F_eff(sigma) over an array, with how each point was obtained.

    ``status`` holds :data:`STATUS_MESSAGES` codes (0 = ok; ``LOW_ACCURACY`` keeps its
    value), ``route`` :data:`ROUTE_NAMES` codes. Values of invalid points are NaN and
    always carry a nonzero status. ``error_estimate`` is the estimated relative error
    of ``feff`` (None unless asked for). ``notes`` names the symbolic steps that were
    skipped (time limit, sympy failure) and the numeric fallback taken.
    """

    sigma: np.ndarray
    feff: np.ndarray
    k_lin: np.ndarray
    x_eff: np.ndarray
    status: np.ndarray
    route: np.ndarray
    error_estimate: np.ndarray | None
    law_name: str = ""
    method: str = "auto"
    notes: tuple[str, ...] = ()     # symbolic steps of the preparation that were skipped, and the fallback
    ratio_at_zero: float = math.inf     # lim F_eff/sigma at sigma -> 0 (1 for an odd law)

    @property
    def ok(self) -> np.ndarray:
        """Points with status 0."""
        return self.status == OK

    @property
    def usable(self) -> np.ndarray:
        """Points with a value (ok or LOW_ACCURACY)."""
        return (self.status == OK) | (self.status == LOW_ACCURACY)

    @property
    def success(self) -> bool:
        return bool(np.all(self.ok))

    @property
    def ratio(self) -> np.ndarray:
        """F_eff / sigma (the NSIM ratio; at sigma = 0 its limit, +inf where F_eff ~ sqrt(sigma))."""
        with np.errstate(divide="ignore", invalid="ignore"):
            r = self.feff / self.sigma
        return np.where((self.sigma == 0) & self.usable, self.ratio_at_zero, r)

    @property
    def message(self) -> str:
        codes, counts = np.unique(self.status, return_counts=True)
        if codes.size == 0:
            return "no points"
        parts = [f"{n} {STATUS_MESSAGES[int(c)]}" if c else f"{n} ok" for c, n in zip(codes, counts)]
        routes, rcounts = np.unique(self.route[self.usable], return_counts=True)
        via = ", ".join(f"{n} by {ROUTE_NAMES[int(r)]}" for r, n in zip(routes, rcounts))
        return "; ".join(parts) + (f" ({via})" if via else "")

    def __repr__(self) -> str:
        return (f"FeffArrays(law={self.law_name!r}, n={self.sigma.size}, success={self.success}, "
                f"message={self.message!r})")
