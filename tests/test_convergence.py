"""Convergence of the fixed-step engine to the reference solution at the order of its method."""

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
    errors = [agreement(simulate(case.replace(sim={"dt": dt})), ref)["rms_deg"] for dt in STEPS]
    return case, ref, errors


def test_error_falls_at_first_order(study):
    # semi-implicit Euler for the arm, explicit Euler for the chambers, exact lags: order 1
    _, _, errors = study
    slope = np.polyfit(np.log(STEPS), np.log(errors), 1)[0]
    assert 0.9 < slope < 1.15, f"slope {slope:.3f}"
    assert all(e1 > e2 for e1, e2 in zip(errors, errors[1:]))


def test_reference_is_converged_far_below_the_engine_error(study):
    case, ref, errors = study
    tighter = simulate_reference(case, rtol=1e-11)
    assert np.sqrt(np.mean(((ref["theta"] - tighter["theta"]) / DEG) ** 2)) < 1e-3 * min(errors)


def test_default_step_error(study, rig):
    case, ref, _ = study
    a = agreement(simulate(case.replace(sim={"dt": rig.sim.dt})), ref)
    assert rig.sim.dt == 2e-4
    assert a["rms_deg"] < 0.05 and a["max_deg"] < 0.1
