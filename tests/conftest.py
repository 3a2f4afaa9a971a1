import math
import os
import tempfile

import pytest

# what pamarm caches on disk (the muscle tables) goes to a folder of this session, not the user's
os.environ.setdefault("PAMARM_CACHE_DIR", tempfile.mkdtemp(prefix="pamarm-test-cache-"))

from pamarm.io.config import load_rig

DEG = math.pi / 180.0


@pytest.fixture(scope="session")
def rig():
    """The built-in rig (the paper's case)."""
    return load_rig()

from hypothesis import settings

# compiled kernels make the first example slow (compilation or cache load): no per-example deadline
settings.register_profile("pamarm", deadline=None)
settings.load_profile("pamarm")
