"""``python -m nsim_theory`` is the ``nsim`` command."""

import sys

from .cli import main

sys.exit(main())
