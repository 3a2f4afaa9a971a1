"""The first-order scheme reproduces, within 1e-9 deg, what it computed before the engine's core was
rewritten (tests/data/euler_golden.npz, generated at commit 4a51847 by
tests/data/make_euler_golden.py, which explains why and when to regenerate it)."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"
sys.path.insert(0, str(DATA))
import make_euler_golden as G  # noqa: E402

GOLDEN = np.load(DATA / "euler_golden.npz")
META = json.loads(str(GOLDEN["meta"]))


@pytest.fixture(scope="module")
def cases(rig):
    return dict(G.cases(G.first_order(rig)))


@pytest.mark.parametrize("name", sorted(META))
def test_first_order_scheme_is_unchanged(cases, name):
    from pamarm.sim.engine import simulate

    meta = META[name]
    r = simulate(cases[name], throw=False)
    assert r.status == meta["status"]
    assert len(r) == meta["rows"]
    theta_deg = r["theta"][::G.DECIMATE] / G.RAD_PER_DEG
    np.testing.assert_allclose(theta_deg, GOLDEN[f"{name}__theta_deg"], rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(r.data[-1], GOLDEN[f"{name}__last_row"], rtol=1e-9, atol=1e-12)
    for key, value in meta["metrics"].items():
        if value is None or (isinstance(value, float) and math.isnan(value)):
            assert math.isnan(r.metrics[key]), key
        else:
            assert r.metrics[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
