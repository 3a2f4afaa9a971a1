"""Defining behaviour of each baseline brake law (model_spec §10), on the sensor frame alone."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pamarm.control.laws import BrakeController, lqr_gains
from pamarm.control.registry import LAWS
from pamarm.params import ControllerParams
from pamarm.sim.engine import Setup, simulate

DEG = math.pi / 180


def controller(rig, law, **changes):
    r = rig.replace(controller=dict(changes, law=law))
    t = Setup(r).pressure.target
    return BrakeController(r, t.area_slope_flexor, t.area_slope_extensor), r


def frame(theta, omega=0.0, f1=0.0, f2=0.0, p1=2e5, p2=7e4):
    return np.array([theta, omega, f1, f2, p1, p2])


def test_law_choices_of_the_rig_file_are_the_registry():
    choices = dict((f.name, f) for f in __import__("dataclasses").fields(ControllerParams))["law"].metadata["choices"]
    assert set(choices) == set(LAWS)


def test_skyhook_torque_is_proportional_to_speed_until_saturation(rig):
    c, r = controller(rig, "skyhook", skyhook_damping=0.8)
    tmax = r.brake.max_torque
    for omega in (-9.0, -2.0, -0.5, 0.0, 0.3, 1.0, 3.0, 6.9, 7.1, 20.0):
        c.step(frame(0.5, omega))
        assert c.output.torque == pytest.approx(min(0.8 * abs(omega), tmax))
    # below saturation the voltage is linear in the speed (linear drive map)
    v1 = c.step(frame(0.5, 1.0))
    v2 = c.step(frame(0.5, 2.0))
    assert v2 == pytest.approx(2 * v1)


def test_bangbang_is_on_only_while_moving_away_from_the_target(rig):
    c, r = controller(rig, "bangbang", bangbang_torque=3.0)
    td = r.task.target
    for theta, omega, on in ((td - 0.1, 2.0, False), (td + 0.1, 2.0, True), (td + 0.1, -2.0, False),
                             (td - 0.1, -2.0, True), (td, 2.0, False)):
        c.step(frame(theta, omega))
        assert c.output.torque == (3.0 if on else 0.0)
        assert c.output.active == (1.0 if on else 0.0)


def test_lqr_gains_match_the_closed_form_and_stabilise(rig):
    s, c, inertia = rig.task.stiffness, 0.01, rig.inertia
    for q in (1.0, 100.0, 1e4):
        kp, kd = lqr_gains(s, c, inertia, q, 1.0)
        # against scipy's general Riccati solver for I e'' = -S e - c e' + u, R = 1
        from scipy.linalg import solve_continuous_are

        am = np.array([[0.0, 1.0], [-s / inertia, -c / inertia]])
        bm = np.array([[0.0], [1.0 / inertia]])
        pm = solve_continuous_are(am, bm, np.diag([q, 1.0]), np.array([[1.0]]))
        k = (bm.T @ pm)[0]
        assert (kp, kd) == pytest.approx((k[0], k[1]), rel=1e-9)
        assert kp == pytest.approx(math.sqrt(s * s + q) - s, rel=1e-9)
        a = np.array([[0, 1], [-(s + kp) / inertia, -(c + kd) / inertia]])
        assert np.all(np.linalg.eigvals(a).real < 0)


@given(st.floats(-0.5, 2.5), st.floats(-15, 15))
def test_clipped_optimal_commands_only_dissipative_desired_torque(rig, theta, omega):
    c, r = controller(rig, "clipped")
    c.step(frame(theta, omega))
    kp, kd = c.params.gains[0], c.params.gains[1]
    desired = -kp * (theta - r.task.target) - kd * omega
    if desired * omega < 0:
        assert c.output.torque == pytest.approx(min(abs(desired), r.brake.max_torque))
    else:
        assert c.output.torque == 0.0


def test_clipped_switching_mode_follows_the_estimated_torque(rig):
    c, r = controller(rig, "clipped", clipped_mode="switching")
    td = r.task.target
    # above the target, moving up: the desired torque is dissipative and far above the estimate
    c.step(frame(td + 0.2, 3.0))
    assert c.output.torque == r.brake.max_torque
    # the estimate rises with the drive's lag; once it passes |u_d| the brake is released
    kp, kd = c.params.gains[0], c.params.gains[1]
    small = frame(td + 0.001, 0.05)
    desired = abs(-kp * 0.001 - kd * 0.05)
    released = False
    for _ in range(200):
        c.step(small)
        if c.output.torque == 0.0:
            released = True
            break
    assert released and desired < r.brake.max_torque
    # moving slowly towards the target from above: u_d < 0 and u_d * omega > 0, not dissipative: off
    assert (-kp * 0.2 + kd * 0.01) * -0.01 > 0
    c.step(frame(td + 0.2, -0.01))
    assert c.output.torque == 0.0


def test_onoff_and_gaussian_latch_at_the_section(rig):
    c, r = controller(rig, "onoff")
    start = r.task.target - r.controller.dissipation_section
    c.step(frame(start - 1e-4, 4.0))
    assert c.output.torque == 0.0
    c.step(frame(start, 4.0))
    assert c.output.torque == r.brake.max_torque
    c.step(frame(start - 0.3, 0.0))  # latched
    assert c.output.torque == r.brake.max_torque
    g, r = controller(rig, "gaussian", gaussian_width=0.1, gaussian_torque=4.0)
    g.step(frame(start - 1e-4))
    assert g.output.torque == 0.0
    td = r.task.target
    for e in (0.0, 0.1, -0.2):
        g.step(frame(td + e))
        assert g.output.torque == pytest.approx(4.0 * math.exp(-0.5 * (e / 0.1) ** 2))


def test_constant_law_always_or_in_the_section(rig):
    c, r = controller(rig, "constant", constant_torque=1.5)
    c.step(frame(0.0))
    assert c.output.torque == 1.5
    c, r = controller(rig, "constant", constant_torque=1.5, constant_window="section")
    c.step(frame(0.0))
    assert c.output.torque == 0.0
    c.step(frame(r.task.target))
    assert c.output.torque == 1.5
    c, r = controller(rig, "constant", constant_torque=50.0)
    c.step(frame(0.0))
    assert c.output.torque == r.brake.max_torque


def test_remaining_law_divides_by_the_remaining_angle(rig):
    c, r = controller(rig, "remaining")
    theta, omega = r.task.target - 0.2, 1.5
    c.step(frame(theta, omega))
    energy = c.output.kinetic_energy + c.output.elastic_energy
    assert c.output.torque == pytest.approx(min(energy / 0.2, r.brake.max_torque))
    c.step(frame(r.task.target + 0.1, 0.5))  # beyond the target: the floor delta
    energy = c.output.kinetic_energy + c.output.elastic_energy
    assert c.output.torque == pytest.approx(min(energy / r.controller.remaining_floor, r.brake.max_torque))


@given(st.sampled_from(sorted(LAWS)), st.floats(-0.5, 2.5), st.floats(-30, 30), st.floats(0, 600),
       st.floats(0, 600), st.floats(0, 4e5), st.floats(0, 4e5))
def test_every_law_commands_a_capacity_within_the_brake_limits(rig, law, theta, omega, f1, f2, p1, p2):
    c, r = controller(rig, law)
    for _ in range(2):
        v = c.step(frame(theta, omega, f1, f2, p1, p2))
        assert 0.0 <= c.output.torque <= r.brake.max_torque
        assert 0.0 <= v <= r.brake.max_voltage
        assert c.output.voltage == v


@pytest.mark.parametrize("law", sorted(LAWS))
def test_the_brake_never_adds_energy_under_any_law(rig, law):
    res = simulate(rig, law=law)
    work = res["work_brake"]
    assert np.all(np.diff(work) <= 1e-12)  # the brake's accumulated work (sum of tau_b omega+ dt) only decreases
    assert res.metrics["brake_energy_j"] > 0.0
    assert res.metrics["energy_residual_ratio"] < 5e-3  # the energy balance still closes
