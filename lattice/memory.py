"""How much memory this machine has free now: big allocations are refused up front, in one line."""

from __future__ import annotations

import os

__all__ = ["available_memory", "gib"]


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
