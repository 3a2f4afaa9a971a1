import math

import numpy as np
import pytest

from pamarm.control.laws import BrakeController
from pamarm.sim.engine import Setup

DEG = math.pi / 180


def _controller(rig, **changes):
    r = rig.replace(controller=changes) if changes else rig
    s = Setup(r)
    t = s.pressure.target
    return BrakeController(r, t.area_slope_flexor, t.area_slope_extensor), r


def frame(theta, omega=0.0, f1=0.0, f2=0.0, p1=2e5, p2=7e4):
    return np.array([theta, omega, f1, f2, p1, p2])


def test_latches_at_section_start_and_stays_on(rig):
    c, r = _controller(rig)
    start = r.task.target - r.controller.dissipation_section
    assert c.step(frame(start - 1e-6, 5.0)) == 0.0
    assert c.output.active == 0.0
    v = c.step(frame(start, 5.0))
    assert v > 0 and c.output.active == 1.0
    c.step(frame(start - 0.2, 5.0))  # falls back below the section: still latched
    assert c.output.active == 1.0


def test_torque_is_energy_over_section(rig):
    c, r = _controller(rig)
    theta, omega = r.task.target - 0.1, 3.0
    load_force = r.gravity_moment * math.sin(theta) / r.arm.pulley_radius
    fe = 20.0
    c.step(frame(theta, omega, load_force + fe + 100.0, 100.0))
    wk = 0.5 * r.inertia * omega**2
    k1 = c.params.area_slope_flexor * 2e5
    we = fe**2 / (2 * k1)
    assert c.output.kinetic_energy == pytest.approx(wk)
    assert c.output.elastic_energy == pytest.approx(we)
    assert c.output.torque == pytest.approx((wk + we) / r.controller.dissipation_section)


def test_remaining_angle_denominator_and_spring_options(rig):
    c, r = _controller(rig, denominator="remaining")
    theta = r.task.target - 0.05
    load_force = r.gravity_moment * math.sin(theta) / r.arm.pulley_radius
    c.step(frame(theta, 1.0, load_force + 5.0, 0.0))  # small F_e: the torque stays below T_max
    wk = 0.5 * r.inertia * 1.0
    we = 25.0 / (2 * c.params.area_slope_flexor * 2e5)
    assert c.output.kinetic_energy == pytest.approx(wk) and c.output.elastic_energy == pytest.approx(we)
    assert c.output.torque == pytest.approx((wk + we) / 0.05)  # D = theta_d - theta, not theta_alpha
    assert c.output.torque < r.brake.max_torque
    c.step(frame(r.task.target - 1e-4, 1.0, load_force + 5.0, 0.0))  # D floored at delta near the target
    energy = c.output.kinetic_energy + c.output.elastic_energy
    assert c.output.torque == pytest.approx(min(energy / r.controller.remaining_floor, r.brake.max_torque))
    s, _ = _controller(rig, spring="sum")
    lf = r.gravity_moment * math.sin(theta) / r.arm.pulley_radius
    s.step(frame(theta, 0.0, lf + 30.0, 0.0))
    k = s.params.area_slope_flexor * 2e5 + s.params.area_slope_extensor * 7e4
    assert s.output.elastic_energy == pytest.approx(900.0 / (2 * k))


def test_torque_is_clipped_and_voltage_in_range(rig):
    c, r = _controller(rig)
    v = c.step(frame(r.task.target, 50.0))
    assert c.output.torque == r.brake.max_torque
    assert v == pytest.approx(r.brake.max_voltage)


def test_no_brake_law_commands_nothing(rig):
    c, r = _controller(rig, law="none")
    assert c.step(frame(r.task.target, 50.0)) == 0.0



def test_the_law_turns_the_encoder_angle_s_sin_and_cos_from_the_last_sample(rig):
    """The law carries the last encoder angle's sin and cos and turns them by the change of angle
    (the first sample, and a jump beyond 0.01 rad, take the library's): over a long walk of the
    angle with jumps, they stay those of the angle, and so does the elastic energy, against a fresh
    controller, whose first sample takes the library's sin."""
    c, _ = _controller(rig)
    rng = np.random.default_rng(3)
    theta = 0.3
    for k in range(20000):
        theta += rng.normal(0.0, 2e-3) if k % 500 else rng.uniform(-0.3, 0.3)  # a jump every 500 samples
        f = frame(theta, 1.0, 120.0, 60.0)
        c.step(f)
        assert abs(c.state.sin_angle - math.sin(theta)) < 1e-13 and abs(c.state.cos_angle - math.cos(theta)) < 1e-13
        if k % 250 == 0:
            fresh, _ = _controller(rig)
            fresh.step(f)
            assert c.output.elastic_energy == pytest.approx(fresh.output.elastic_energy, rel=1e-9, abs=1e-15)
    assert c.state.angle == theta
