"""Convergence of the fixed-step schemes to the reference solution."""

import math

import numpy as np
import pytest

from pamarm.sim.engine import simulate
from pamarm.sim.reference import agreement, simulate_reference

DEG = math.pi / 180.0
STEPS = (1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5)  # all divide the 1 ms control period


@pytest.fixture(scope="module")
def study(rig):
    # 0.8 s: the rise, the overshoot and the brake's action, which is where the error is made
    case = rig.replace(sim={"duration": 0.8})
    ref = simulate_reference(case, rtol=1e-9)
    errors = {scheme: [agreement(simulate(case.replace(sim={"dt": dt, "scheme": scheme})), ref)["rms_deg"]
                       for dt in STEPS]
              for scheme in ("euler", "midpoint")}
    return case, ref, errors


def test_euler_error_falls_at_first_order(study):
    # semi-implicit Euler for the arm, explicit Euler for the chambers, exact lags: order 1
    _, _, errors = study
    e = errors["euler"]
    slope = np.polyfit(np.log(STEPS), np.log(e), 1)[0]
    assert 0.9 < slope < 1.15, f"slope {slope:.3f}"
    assert all(e1 > e2 for e1, e2 in zip(e, e[1:]))


def test_midpoint_error_falls_faster_than_first_order(study):
    # second order where the model is smooth; the ISO 6358 flow grows as the square root of the
    # pressure difference after each valve step (above its narrow laminar band), which leaves an
    # error of order 1.5 on this case: halving the step divides it by about 2**1.5 = 2.8
    _, _, errors = study
    e, u = errors["midpoint"], errors["euler"]
    ratios = [a / b for a, b in zip(e, e[1:])]
    assert all(r > 2.2 for r in ratios), ratios
    assert all(a / b < 2.2 for a, b in zip(u, u[1:]))
    slope = np.polyfit(np.log(STEPS[:3]), np.log(e[:3]), 1)[0]
    assert 1.35 < slope < 2.1, f"slope {slope:.3f}"
    # one step per control period beats the first-order scheme at 16 steps per period
    assert e[0] < u[-1]


def test_reference_is_converged_far_below_the_engine_error(study):
    case, ref, errors = study
    tighter = simulate_reference(case, rtol=1e-11)
    assert np.sqrt(np.mean(((ref["theta"] - tighter["theta"]) / DEG) ** 2)) < 1e-2 * min(min(e) for e in errors.values())


def test_default_step_and_scheme(study, rig):
    case, ref, errors = study
    assert (rig.sim.scheme, rig.sim.dt) == ("midpoint", 1e-3)
    a = agreement(simulate(case), ref)
    # the default is more accurate than the first-order scheme at its old default step, 0.2 ms
    old = agreement(simulate(case.replace(sim={"scheme": "euler", "dt": 2e-4})), ref)
    assert a["rms_deg"] < old["rms_deg"] and a["max_deg"] < old["max_deg"]
    assert a["rms_deg"] < 0.01 and a["max_deg"] < 0.03
