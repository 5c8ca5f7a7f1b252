import os

from hypothesis import settings

settings.register_profile("ci", deadline=None, print_blob=True, derandomize=True)  # same examples every CI run
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")
