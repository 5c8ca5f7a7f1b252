"""How much memory this machine has free now: big allocations are refused up front, in one line."""

from __future__ import annotations

import os

__all__ = ["available_memory", "gib", "peak_memory_mb", "keep_freed_memory", "freed_memory_kept"]


def available_memory() -> int:
    """Bytes of memory available now (``MemAvailable``; total physical memory if unknown)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def gib(nbytes: float) -> str:
    """``nbytes`` in GiB for a message: ``'3.20 GiB'``, or ``'2.06e+05 GiB'`` when beyond any machine."""
    value = nbytes / 2 ** 30
    return f"{value:.2f} GiB" if value < 1000 else f"{value:.3g} GiB"


def peak_memory_mb() -> float | None:
    """Peak resident memory of this process so far, in MB (``resource.getrusage``; None where
    the platform has no ``resource`` module)."""
    try:
        import resource
    except ImportError:
        return None
    import sys
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(peak / (2 ** 20 if sys.platform == "darwin" else 2 ** 10), 1)    # bytes on macOS, KiB on Linux


_KEPT = False


def keep_freed_memory() -> bool:
    """Ask glibc's malloc to serve every allocation from the heap and never give freed memory
    back (``mallopt``: no mmap, no trimming): the process then reuses its own pages for the
    large temporaries of each Newton iteration instead of having the kernel map and zero fresh
    ones. On large networks that removes most of the system time for a few percent more peak
    memory (docs/lattice.md, "Decay against sphere size"). Process-wide and irreversible, so only
    the command-line faces call it (never the library on import). False where glibc is absent."""
    import ctypes
    import ctypes.util
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    global _KEPT
    m_trim_threshold, m_top_pad, m_mmap_max = -1, -2, -4
    _KEPT = bool(mallopt(m_mmap_max, 0)) and bool(mallopt(m_trim_threshold, 2 ** 31 - 1)) \
        and bool(mallopt(m_top_pad, 64 << 20))
    return _KEPT


def freed_memory_kept() -> bool:
    """Whether :func:`keep_freed_memory` took effect in this process (for records of a run)."""
    return _KEPT
