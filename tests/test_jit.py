"""pamarm._jit: a compiled function is built without wrappers for compiled callers, with them for
Python, and the disk cache keeps the two builds apart; a callee build not yet there is taken from
the entry's; a function marked ``entry=True`` has one build for both."""

import json
import os
import subprocess
import sys

import pytest

from pamarm._jit import NOJIT

pytestmark = pytest.mark.skipif(NOJIT, reason="about numba's builds; PAMARM_NOJIT=1 has none")

MODULE = '''
from pamarm._jit import jit

@jit
def inner(x):
    return 2.0 * x + 1.0

@jit
def outer(x):
    return inner(x) * inner(-x)

@jit(entry=True)
def both(x):
    return x - 1.0

@jit
def uses_both(x):
    return both(x) + 10.0
'''

PROBE = '''
import json, sys
sys.path.insert(0, sys.argv[1])
from pamarm._jit import call, is_cached
import jitprobe as m

def wrapped(d):
    """Which builds of ``d`` carry numba's CPython wrapper (by its symbol in their code)."""
    return [c.fndesc.llvm_cpython_wrapper_name in c.library.get_llvm_str() for c in d.overloads.values()]

out = {"cached_before": is_cached(m.outer)}
for step in sys.argv[2].split(","):
    if step == "outer":
        out["outer"] = call(m.outer, 3.0)
    elif step == "inner":
        out["inner"] = m.inner(3.0)
    elif step == "both":
        out["both"] = m.both(3.0), m.uses_both(3.0)
out.update(
    cached_after=is_cached(m.outer),
    inner_callee_wrapped=wrapped(m.inner), inner_entry_wrapped=wrapped(m.inner.entry),
    outer_entry_wrapped=wrapped(m.outer.entry),
    inner_callee_misses=sum(m.inner._cache_misses.values()), inner_callee_hits=sum(m.inner._cache_hits.values()),
    outer_entry_hits=sum(m.outer.entry._cache_hits.values()),
    outer_entry_misses=sum(m.outer.entry._cache_misses.values()),
    both_is_its_entry=m.both.entry is m.both, both_wrapped=wrapped(m.both),
    both_misses=sum(m.both._cache_misses.values()),
)
print(json.dumps(out))
'''


@pytest.fixture
def probe(tmp_path):
    (tmp_path / "jitprobe.py").write_text(MODULE)

    def run(steps, cache):
        env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / cache)}
        env.pop("PAMARM_NOJIT", None)
        r = subprocess.run([sys.executable, "-c", PROBE, str(tmp_path), steps], capture_output=True, text=True,
                           env=env, timeout=300)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)

    return run


def test_callees_have_no_wrapper_python_calls_the_entry_and_the_cache_keeps_both(probe):
    first = probe("outer,inner", "cache")
    assert first["outer"] == (2.0 * 3.0 + 1.0) * (-2.0 * 3.0 + 1.0) and first["inner"] == 7.0
    # the callee build that outer's code uses has no CPython wrapper; Python's builds have one
    assert first["inner_callee_wrapped"] == [False] and first["inner_callee_misses"] == 1
    assert first["inner_entry_wrapped"] == [True] and first["outer_entry_wrapped"] == [True]
    assert not first["cached_before"] and first["cached_after"]
    assert first["outer_entry_misses"] == 1
    # a second process loads outer's entry from the disk cache and builds nothing
    second = probe("outer", "cache")
    assert second["cached_before"] and second["outer"] == first["outer"]
    assert second["outer_entry_hits"] == 1 and second["outer_entry_misses"] == 0
    assert second["inner_callee_wrapped"] == []  # outer came from the cache: its callee was never needed


def test_a_missing_callee_build_is_taken_from_the_entry(probe):
    # in one process: inner called from Python first, then outer, which needs inner as a callee
    alone = probe("inner,outer", "one")
    assert alone["inner_callee_misses"] == 0 and alone["inner_callee_hits"] == 1  # the entry, saved when built
    assert alone["outer"] == (2.0 * 3.0 + 1.0) * (-2.0 * 3.0 + 1.0)
    # across processes: the entry built by one process serves the next as the callee, from disk
    probe("inner", "two")
    later = probe("outer", "two")
    assert later["inner_callee_misses"] == 0 and later["inner_callee_hits"] == 1
    assert later["outer"] == alone["outer"]


def test_an_entry_function_has_one_build_for_both_kinds_of_caller(probe):
    r = probe("both", "three")
    assert r["both"] == [2.0, 12.0]
    assert r["both_is_its_entry"] and r["both_wrapped"] == [True] and r["both_misses"] == 1


def test_pamarm_loads_numba_without_scipy_linalg_and_numba_keeps_its_blas(tmp_path):
    # numba's import-time check for a BLAS imports all of scipy.linalg; pamarm skips it and sets the
    # flag as the check would: a run imports no scipy.linalg, and the user's own compiled np.dot and
    # np.convolve still work (np.dot looks for the BLAS itself when it is compiled)
    code = """
import sys
import numpy as np
import pamarm
r = pamarm.simulate(duration_s=0.2)
print("scipy.linalg" in sys.modules, r.status)
import numba
import numba.np.arraymath as arraymath
print(arraymath._HAVE_BLAS)
@numba.njit
def f(a, b):
    return np.dot(a, b), np.convolve(a, b)
a, b = np.arange(3.0), np.array([1.0, -2.0, 0.5])
d, c = f(a, b)
print(d == np.dot(a, b), np.allclose(c, np.convolve(a, b)))
"""
    env = dict(os.environ)
    env.pop("PAMARM_NOJIT", None)
    # the suite's numba cache (the run may still compile into it: the time a first run takes on a busy machine)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600,
                          cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False", "ok", "True", "True", "True"], done.stdout
