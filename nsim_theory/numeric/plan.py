"""What :func:`~nsim_theory.numeric.prepare` builds once per law and the routes read: a record.

A :class:`Plan` holds values: the law's kernels, the bound of its weak series, Newton's
tables, a closed form and where it is trusted. What is costly and not always needed (the
40-digit series algebra, the closed form's error against mpmath) is a :class:`Deferred`,
given by the preparation how to compute it and computed on first use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Generic, TypeVar

if TYPE_CHECKING:
    from ..existence import KnlProfile
    from ..laws import Law
    from .kernels import Kernel
    from .series import WeakSeries
    from .tables import LazyTable, Table

__all__ = ["Plan", "Deferred"]

T = TypeVar("T")
_UNBUILT = object()


class Deferred(Generic[T]):
    """A value computed by ``build()`` on first use, then kept."""

    __slots__ = ("_build", "_value")

    def __init__(self, build: Callable[[], T]) -> None:
        self._build, self._value = build, _UNBUILT

    @property
    def built(self) -> bool:
        """Whether the value has been computed."""
        return self._value is not _UNBUILT

    @property
    def value(self) -> T:
        if self._value is _UNBUILT:
            self._value = self._build()
        return self._value


@dataclass
class Plan:
    """Everything :func:`~nsim_theory.numeric.evaluate` prepares once per law (cached; see
    :func:`~nsim_theory.numeric.prepare`)."""

    law: Law
    k0: float
    hi: float                  # right end of the domain (gamma < hi)
    m: float                   # right end of the odd domain (x_eff < m)
    sigma_max: float
    invertible: bool
    k: dict[str, Kernel] = field(default_factory=dict)
    series_bound: float = 0.0        # the weak series' radius is below this (it is built on demand)
    series_reach: float = math.inf   # the series route serves no stress above this (0: a Piecewise switch)
    lazy_series: Deferred[WeakSeries | None] | None = None   # None: f has no Taylor coefficients at 0
    #: lim F_eff/sigma at 0 from the leading Taylor terms alone (None where only the series can tell)
    leading_ratio: Callable[[], float | None] | None = None
    closed: dict[str, Callable] | None = None
    closed_source: dict[str, str] = field(default_factory=dict)
    closed_trust: tuple[float, float] = (math.inf, -math.inf)
    lazy_closed_error: Deferred[float] | None = None   # the closed forms' error against mpmath
    gamma_table: Table | None = None
    gamma_edge_table: Table | LazyTable | None = None
    x_table: Table | None = None
    x_edge_table: Table | LazyTable | None = None
    sigma_edge: float = math.inf   # sigma above which gamma is solved in y = hi - gamma
    dk_edge: float = math.inf      # Delta k above which x_eff is solved in z = m - x_eff
    dk_max: float = math.inf       # sup (f~' - k0) on (0, m)
    notes: list[str] = field(default_factory=list)
    profile: KnlProfile | None = None   # set where k_nl is not monotonic

    def trusted_series_radius(self) -> float:
        return min(self.series.radius, self.series_reach) if self.series is not None else 0.0

    @property
    def series(self) -> WeakSeries | None:
        """The weak-regime series (built on first use: 40-digit series algebra)."""
        return self.lazy_series.value if self.lazy_series is not None else None

    @property
    def ratio_at_zero(self) -> float:
        """lim F_eff/sigma at sigma -> 0: from the leading terms while the series is unbuilt
        (a first F_eff away from 0 need not pay the 40-digit series algebra)."""
        if self.lazy_series is not None and not self.lazy_series.built and self.leading_ratio is not None:
            got = self.leading_ratio()
            if got is not None:
                return got
        series = self.series
        return series.ratio_at_zero if series is not None else math.inf

    @property
    def closed_error(self) -> float:
        """Max relative error of the closed forms against 20-digit mpmath on their trusted
        interval (measured on first use: only error estimates need it)."""
        if self.closed is None or self.lazy_closed_error is None:
            return math.inf
        return self.lazy_closed_error.value
