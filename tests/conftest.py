import os

import pytest
from hypothesis import settings

settings.register_profile("ci", deadline=None, print_blob=True, derandomize=True)  # same examples every CI run
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


@pytest.fixture(scope="session")
def all_verdicts():
    """Every claim's verdict, computed once per test session (``nsim_theory.claims.verify`` is
    deterministic; ~15 s): the claims tests, the docs pages and the report share it."""
    from nsim_theory.claims import verify
    return tuple(verify())
