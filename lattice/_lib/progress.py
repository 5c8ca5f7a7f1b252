"""The progress logger of lattice's long computations.

Reference realisations, macro strain steps and scene phases report at INFO on the logger
``lattice.progress``; ``nsim scene run`` shows it on stderr, a library user turns it on with
:mod:`logging`. Library code never prints.
"""

from __future__ import annotations

import logging

__all__ = ["log"]

log = logging.getLogger("lattice.progress")
