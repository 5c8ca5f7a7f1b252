"""The disk caches of the installed packages, as folders of named files to list and clear.

Each package declares its caches in the ``nsim.caches`` entry-point group as :class:`CacheFolder`
records (nsim_theory the symbolic results of :mod:`nsim_theory.shape_cache`; lattice its scene
cache), so ``nsim cache`` covers both without nsim_theory importing lattice. A cache is only ever
cleared file by file, and only files whose names match its own patterns: a cache folder that a
user points at a shared or mixed folder loses nothing else.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Callable

from . import shape_cache

__all__ = ["CacheFolder", "SYMBOLIC", "cache_folders", "describe", "clear"]


@dataclass(frozen=True)
class CacheFolder:
    """One disk cache: where it is, which files are its entries, what kind each entry is.

    ``folder()`` gives the folder in use now (None: the cache is switched off); ``patterns`` are
    globs relative to it that match exactly the cache's own files; ``kind(path)`` names an entry's
    kind for listing, ``stale(path)`` says whether no current code can use it (kept entries of
    older library versions)."""

    name: str
    description: str
    folder: Callable[[], Path | None]
    patterns: tuple[str, ...]
    kind: Callable[[Path], str]
    stale: Callable[[Path], bool] = lambda path: False

    def files(self) -> list[Path]:
        """The cache's entry files, sorted; none where the folder is off or absent."""
        root = self.folder()
        if root is None or not root.is_dir():
            return []
        return sorted({p for pattern in self.patterns for p in root.glob(pattern) if p.is_file()})


def _symbolic_kind(path: Path) -> str:
    step, _, _ = path.stem.rpartition("-")
    return (step or path.stem) + (" (pickle, never read)" if path.suffix == ".pickle" else "")


def _symbolic_stale(path: Path) -> bool:
    return path.suffix == ".pickle" or path.parent.name != shape_cache.fingerprint()


#: the symbolic results of a law's shape (:mod:`nsim_theory.shape_cache`), one folder per
#: library fingerprint: a folder of another fingerprint belongs to other code and is never read
SYMBOLIC = CacheFolder("symbolic", "sympy results of each law shape's symbolic steps (nsim_theory)",
                       shape_cache.cache_dir, ("*/*.json", "*/*.pickle"), _symbolic_kind, _symbolic_stale)


def cache_folders() -> list[CacheFolder]:
    """Every installed package's caches (the ``nsim.caches`` entry points), by name."""
    found = [ep.load() for ep in entry_points(group="nsim.caches")]
    return sorted((c for c in found if isinstance(c, CacheFolder)), key=lambda c: c.name)


def describe(cache: CacheFolder) -> dict:
    """Folder, entry count and bytes, per kind, and how many entries are stale."""
    files = cache.files()
    kinds: dict[str, dict] = {}
    stale = 0
    for path in files:
        st = path.stat()
        k = kinds.setdefault(cache.kind(path), {"entries": 0, "bytes": 0})
        k["entries"] += 1
        k["bytes"] += st.st_size
        stale += bool(cache.stale(path))
    times = [p.stat().st_mtime for p in files]
    folder = cache.folder()
    return {"name": cache.name, "description": cache.description,
            "folder": None if folder is None else str(folder), "entries": len(files),
            "bytes": sum(k["bytes"] for k in kinds.values()), "stale_entries": stale,
            "oldest": min(times, default=None), "newest": max(times, default=None),
            "kinds": dict(sorted(kinds.items()))}


def clear(cache: CacheFolder, *, older_than_s: float | None = None, stale_only: bool = False,
          dry_run: bool = False) -> dict:
    """Remove the cache's entries (those older than ``older_than_s`` seconds, or only the stale ones
    when asked); ``dry_run`` removes nothing and says what would go. Folders the removal empties
    are removed too; nothing that is not one of the cache's own files is touched."""
    now = time.time()
    chosen = [p for p in cache.files()
              if (older_than_s is None or now - p.stat().st_mtime > older_than_s)
              and (not stale_only or cache.stale(p))]
    size = sum(p.stat().st_size for p in chosen)
    if not dry_run:
        for path in chosen:
            path.unlink(missing_ok=True)
        root = cache.folder()
        for parent in sorted({p.parent for p in chosen}, key=lambda p: len(p.parts), reverse=True):
            if root is not None and parent != root and parent.is_dir() and not any(parent.iterdir()):
                parent.rmdir()
    return {"name": cache.name, "entries": len(chosen), "bytes": size, "dry_run": dry_run}
