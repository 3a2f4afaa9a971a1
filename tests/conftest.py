import math
import os
import signal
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


#: the signal the next fork of this process sends to the parent (see ``signal_after_fork``)
_AFTER_FORK: list = []


def _signal_after_fork():
    if _AFTER_FORK:
        os.kill(os.getpid(), _AFTER_FORK.pop())


@pytest.fixture
def signal_after_fork():
    """``arm(signum)``: the next fork of this process sends ``signum`` to this (the parent)
    process from the fork's own callbacks, as a Ctrl-C that comes just while a process forks.
    A fork hook cannot be removed once registered: it is registered once and stays unarmed."""
    if not hasattr(os, "register_at_fork"):
        pytest.skip("no fork on this system")
    if not getattr(_signal_after_fork, "registered", False):
        os.register_at_fork(after_in_parent=_signal_after_fork)
        _signal_after_fork.registered = True
    yield _AFTER_FORK.append
    _AFTER_FORK.clear()

from hypothesis import settings

# compiled kernels make the first example slow (compilation or cache load): no per-example deadline
settings.register_profile("pamarm", deadline=None)
settings.load_profile("pamarm")


@pytest.fixture
def ctrl_c_raises():
    """Ctrl-C raises KeyboardInterrupt in this process for the test (Python's own handler),
    whatever an earlier test left installed; put back afterwards."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)
