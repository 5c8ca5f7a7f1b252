"""keep_freed_memory: freed temporaries are reused, not mapped and zeroed again."""

import subprocess
import sys

import pytest

SCRIPT = """
import resource, sys
import numpy as np
if sys.argv[1] == "keep":
    from lattice._lib.memory import keep_freed_memory
    assert keep_freed_memory()
for _ in range(3):
    np.ones(8_000_000)             # warm up: 64 MB
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    np.ones(8_000_000)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", SCRIPT, mode], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt")
def test_freed_memory_is_reused():
    default, kept = _faults("default"), _faults("keep")
    # by default each 64 MB array is a fresh mmap, faulted in page by page; kept, the heap is reused
    assert default > 1000
    assert kept < default / 20
