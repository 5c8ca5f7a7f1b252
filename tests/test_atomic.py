"""nsim_theory.atomic: atomic writes keep the permissions an ordinary write would give."""

import os
import stat

from nsim_theory.atomic import write_atomic


def test_atomic_file_gets_umask_mode_not_mkstemp_0600(tmp_path):
    old = os.umask(0o022)
    try:
        p = write_atomic(tmp_path / "sub" / "a.json", "{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE(p.stat().st_mode) == 0o644
    assert p.read_text() == "{}"
    assert not list(p.parent.glob(".a.json.*.tmp"))
