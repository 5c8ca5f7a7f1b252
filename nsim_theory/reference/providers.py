"""Reference providers: each package contributes its cases through an entry-point group.

A provider is a :class:`Provider` exposed as ``module:PROVIDER`` in the
``nsim.reference_providers`` group of pyproject.toml. ``generate(quick)`` computes its
cases from scratch; ``compute(case)`` recomputes one case's outputs from the inputs stored
in it (the test that the shipped data is not stale, and that the lattice cases are
reproduced by the project's own solver).
"""

from __future__ import annotations

import platform
import time
from dataclasses import dataclass
from importlib.metadata import entry_points, version
from typing import Callable, Iterable

from ..errors import NsimError

__all__ = ["Provider", "providers", "generate", "GROUP"]

GROUP = "nsim.reference_providers"


@dataclass(frozen=True)
class Provider:
    """One package's reference cases."""

    name: str
    kinds: tuple[str, ...]                         # case kinds it produces
    generate: Callable[..., list[dict]]            # generate(quick: bool = False, progress=None) -> cases
    compute: Callable[[dict], dict]                # compute(case) -> the case with freshly computed outputs


def providers() -> dict[str, Provider]:
    """Every installed provider, by name (a package that cannot be imported contributes none)."""
    out = {}
    for ep in sorted(entry_points(group=GROUP), key=lambda e: e.name):
        try:
            prov = ep.load()
        except ImportError:
            continue
        out[prov.name] = prov
    return out


def _versions() -> dict:
    out = {"python": platform.python_version()}
    for dist in ("nsim", "sympy", "mpmath", "numpy", "scipy"):
        try:
            out[dist] = version(dist)
        except Exception:  # pragma: no cover - all are dependencies
            pass
    return out


def generate(names: Iterable[str] | None = None, *, quick: bool = False, command: str = "",
             progress: Callable[[str], None] | None = None) -> dict:
    """A new reference document from the providers ``names`` (default: all installed)."""
    from .document import VERSION, validate
    known = providers()
    chosen = list(known) if names is None else list(names)
    unknown = [n for n in chosen if n not in known]
    if unknown:
        raise NsimError(f"unknown reference provider(s) {', '.join(unknown)}; installed: {', '.join(known)}")
    t0 = time.perf_counter()
    cases: list[dict] = []
    for name in chosen:
        for case in known[name].generate(quick=quick, progress=progress):
            cases.append({**case, "provider": name})
    doc = {"format": "nsim-reference", "version": VERSION,
           "generator": {"command": command, "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
                         "versions": _versions(), "providers": chosen, "quick": quick,
                         "seconds": round(time.perf_counter() - t0, 1)},
           "cases": cases}
    return validate(doc, source="generated document")
