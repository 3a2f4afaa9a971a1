import math

import pytest

from pamarm.control.pressure import InfeasibleError, solve_pressures
from pamarm.models.arm import gravity_torque
from pamarm.sim.model import muscle_sample
from pamarm.sim.engine import Setup, muscle_table

DEG = math.pi / 180


def test_model_spec_section4_pressures(rig):
    t = muscle_table(rig.muscle)
    hold = solve_pressures(rig, t, 0.0, rig.task.stiffness)
    target = solve_pressures(rig, t, rig.task.target, rig.task.stiffness)
    assert hold.flexor / 1e3 == pytest.approx(91.5, abs=0.1)
    assert hold.extensor / 1e3 == pytest.approx(158.0, abs=0.1)
    assert target.flexor / 1e3 == pytest.approx(196.1, abs=0.1)
    assert target.extensor / 1e3 == pytest.approx(70.8, abs=0.1)
    assert (target.area_slope_flexor, target.area_slope_extensor) == pytest.approx((0.0479, 0.0881), abs=1e-4)


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 60.0, 75.0])
def test_static_equilibrium_and_stiffness(rig, angle_deg):
    """At rest at the commanded angle with the commanded pressures the net torque is zero, and the
    joint stiffness (finite difference of the kernel's torque at fixed air mass) is S_d."""
    s = Setup(rig)
    angle = angle_deg * DEG
    ps = solve_pressures(rig, s.table, angle, rig.task.stiffness)
    patm = rig.pneumatics.atmospheric_pressure
    f1, f2, *_ = muscle_sample(s.plant, s.packed_table, angle, patm + ps.flexor, patm + ps.extensor)
    net = rig.arm.pulley_radius * (f1 - f2) + gravity_torque(angle, rig.gravity_moment)
    assert abs(net) < 1e-9 * rig.gravity_moment + 1e-6
    h = 1e-5
    tau = lambda th: rig.arm.pulley_radius * (lambda f: f[0] - f[1])(  # noqa: E731
        muscle_sample(s.plant, s.packed_table, th, patm + ps.flexor, patm + ps.extensor))
    stiffness = -(tau(angle + h) - tau(angle - h)) / (2 * h)
    assert stiffness == pytest.approx(rig.task.stiffness, rel=2e-3)


def test_infeasible_requests_name_the_limit(rig):
    t = muscle_table(rig.muscle)
    with pytest.raises(InfeasibleError, match="below 0 kPa"):
        solve_pressures(rig, t, rig.task.target, 0.2)
    with pytest.raises(InfeasibleError, match="above pneumatics.max_pressure"):
        solve_pressures(rig, t, rig.task.target, 60.0)
    with pytest.raises(InfeasibleError, match="outside the model's range"):
        solve_pressures(rig, t, 115 * DEG, rig.task.stiffness)
