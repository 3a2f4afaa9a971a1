"""pamarm._jit: a compiled function is built without wrappers for compiled callers, with them for
Python, and the disk cache keeps the two builds apart."""

import json
import os
import subprocess
import sys
import textwrap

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
'''

PROBE = '''
import json, sys
sys.path.insert(0, sys.argv[1])
import numba
from pamarm._jit import call, is_cached
import jitprobe as m

before = is_cached(m.outer)
value = call(m.outer, 3.0)
direct = m.inner(3.0)
sig = (numba.float64,)
def wrapped(d):
    """Which builds of ``d`` carry numba's CPython wrapper (by its symbol in their code)."""
    return [c.fndesc.llvm_cpython_wrapper_name in c.library.get_llvm_str() for c in d.overloads.values()]
print(json.dumps({
    "cached_before": before, "cached_after": is_cached(m.outer), "value": value, "direct": direct,
    "inner_callee_wrapped": wrapped(m.inner), "inner_entry_wrapped": wrapped(m.inner.entry),
    "outer_entry_wrapped": wrapped(m.outer.entry),
    "outer_entry_hits": sum(m.outer.entry._cache_hits.values()),
    "outer_entry_misses": sum(m.outer.entry._cache_misses.values()),
}))
'''


def _probe(folder, cache):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    env.pop("PAMARM_NOJIT", None)
    r = subprocess.run([sys.executable, "-c", PROBE, str(folder)], capture_output=True, text=True, env=env,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_callees_have_no_wrapper_python_calls_the_entry_and_the_cache_keeps_both(tmp_path):
    (tmp_path / "jitprobe.py").write_text(textwrap.dedent(MODULE))
    cache = tmp_path / "cache"
    first = _probe(tmp_path, cache)
    assert first["value"] == (2.0 * 3.0 + 1.0) * (-2.0 * 3.0 + 1.0) and first["direct"] == 7.0
    # the callee build that outer's code uses has no CPython wrapper; Python's build has one
    assert first["inner_callee_wrapped"] == [False]
    assert first["inner_entry_wrapped"] == [True] and first["outer_entry_wrapped"] == [True]
    assert not first["cached_before"] and first["cached_after"]
    assert first["outer_entry_misses"] == 1
    # a second process loads outer's entry from the disk cache and builds nothing
    second = _probe(tmp_path, cache)
    assert second["cached_before"] and second["value"] == first["value"]
    assert second["outer_entry_hits"] == 1 and second["outer_entry_misses"] == 0
    assert second["inner_callee_wrapped"] == []  # outer came from the cache: its callee was never needed
