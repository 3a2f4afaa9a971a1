import math

import pytest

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
