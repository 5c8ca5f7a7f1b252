"""The scene cache's folder and entries, for ``nsim scene run`` and ``nsim cache``.

Reference curves (``reference-<key>.npz``) and macro boxes (``macro-<geometry>-<key>.*``) live in
``$NSIM_CACHE`` (default ``~/.cache/nsim/lattice``) unless a run names its own ``--cache``.
"""

from __future__ import annotations

import os
from pathlib import Path

from nsim_theory.caches import CacheFolder

__all__ = ["default_scene_cache", "SCENE_CACHE"]


def default_scene_cache() -> Path:
    """The scene cache a run uses when it names none: ``$NSIM_CACHE``, else ``~/.cache/nsim/lattice``."""
    return Path(os.environ.get("NSIM_CACHE") or Path.home() / ".cache" / "nsim" / "lattice")


def _kind(path: Path) -> str:
    return path.name.split("-", 1)[0]


#: the default scene cache as ``nsim cache`` lists and clears it
SCENE_CACHE = CacheFolder("scenes", "reference curves and macro boxes of the lattice scenes (lattice)",
                          default_scene_cache, ("reference-*", "macro-*"), _kind)
