"""The plant as python-control systems (pamarm.interop.control): the linearisation against finite
differences of the nonlinear model, its ringing against the no-brake simulation, the frequency table."""

import math
import sys

import control as ct
import numpy as np
import pytest

import pamarm
from pamarm.errors import ParameterError
from pamarm.interop import control as PC

#: finite-difference steps per state: 1e-5 of each one's scale (rad, rad/s, Pa)
STEPS = np.array([1e-5, 1e-4, 1.0, 1.0, 1.0, 1.0])


def _central(f, x0, steps):
    cols = []
    for j, h in enumerate(steps):
        e = np.zeros_like(x0)
        e[j] = h
        cols.append((f(x0 + e) - f(x0 - e)) / (2 * h))
    return np.array(cols).T


@pytest.mark.parametrize("point", [{}, {"angle_deg": 45.0, "load_n": 0.0, "stiffness_nm_per_deg": 0.2},
                                   {"load_n": 15.0, "brake_damping": 0.3}])
def test_the_linearisation_against_finite_differences_of_the_nonlinear_model(point):
    op = PC.operating_point(**point)
    x0, u0 = op.state, op.input
    # an equilibrium: every rate is zero there
    rates = PC.plant_rates(op, x0, u0)
    assert abs(rates[1]) < 1e-9 and np.all(np.abs(rates[2:]) < 1e-6)
    A, B, C, D = PC.jacobians(op)
    A_fd = _central(lambda x: PC.plant_rates(op, x, u0), x0, STEPS)
    B_fd = _central(lambda u: PC.plant_rates(op, x0, u), u0, STEPS[2:4])
    C_fd = _central(lambda x: PC.plant_outputs(op, x), x0, STEPS)
    # the analytic slopes of the muscle table against the slopes of its interpolation: within the
    # table's spacing (1e-3); the rest is exact up to the differences' rounding
    np.testing.assert_allclose(A, A_fd, rtol=1e-3, atol=1e-9 * np.abs(A).max())
    np.testing.assert_allclose(B, B_fd, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(C, C_fd, rtol=1e-3, atol=1e-12)
    # the mechanical stiffness is the joint stiffness the pressure controller was asked for, plus gravity's
    rig = op.rig
    stiffness = -A[1, 0] * rig.inertia
    assert stiffness == pytest.approx(rig.task.stiffness + rig.gravity_moment * math.cos(op.angle), rel=2e-3)


def test_the_state_space_is_named_and_agrees_with_python_controls_own_linearisation():
    lin = PC.linearize()
    assert isinstance(lin, ct.StateSpace)
    assert lin.state_labels == list(PC.STATES) and lin.input_labels == list(PC.INPUTS)
    assert lin.output_labels == list(PC.OUTPUTS)
    nl = PC.nonlinear_system()
    x0, u0 = nl.operating_point
    theirs = ct.linearize(nl, x0, u0)  # python-control's forward differences
    np.testing.assert_allclose(lin.A, theirs.A, rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(lin.B, theirs.B, rtol=1e-3, atol=1e-9)


def test_small_steps_of_the_nonlinear_system_follow_the_linear_response():
    nl, lin = PC.nonlinear_system(), PC.linearize()
    x0, u0 = nl.operating_point
    T = np.linspace(0.0, 0.4, 401)
    step = 2e3  # Pa on the flexor's command
    outs = []
    for sign in (1.0, -1.0):
        U = np.tile(u0[:, None], (1, T.size))
        U[0] += sign * step
        outs.append(ct.input_output_response(nl, T, U, X0=x0, solve_ivp_method="LSODA",
                                             solve_ivp_kwargs={"rtol": 1e-9, "atol": 1e-9}).outputs)
    fd = (outs[0] - outs[1]) / (2 * step)
    U = np.zeros((2, T.size))
    U[0] = 1.0
    y = ct.forced_response(lin, T, U).outputs
    assert np.abs(fd[0] - y[0]).max() < 0.01 * np.abs(y[0]).max()  # the angle
    assert np.abs(fd[2] - y[2]).max() < 0.05 * np.abs(y[2]).max()  # the flexor's force


def test_the_predicted_ringing_matches_the_no_brake_simulation():
    fn, zeta = PC.arm_mode(PC.linearize())
    predicted = 1.0 / (fn * math.sqrt(1 - zeta * zeta))
    run = pamarm.simulate(law="none")
    measured = PC.peak_period(run["time"], run["theta"], skip=1)  # after the first, large swing
    assert measured == pytest.approx(predicted, rel=0.01)
    assert PC.peak_period(run["time"], run["theta"]) == pytest.approx(predicted, rel=0.03)


def test_peak_period_of_a_known_signal():
    t = np.linspace(0, 5, 5001)
    assert PC.peak_period(t, np.exp(-0.2 * t) * np.sin(2 * np.pi * 1.7 * t)) == pytest.approx(1 / 1.7, rel=1e-4)
    assert math.isnan(PC.peak_period(t, t))


def test_the_frequency_table_shows_more_ringing_under_load():
    table = PC.frequency_table(loads_n=(0.0, 5.0, 15.0), stiffnesses_nm_per_deg=(0.05, 0.1))
    ok = table[table.status == "ok"]
    for _, rows in ok.groupby("stiffness_nm_per_deg"):
        assert rows["damping_ratio"].is_monotonic_decreasing  # the paper: more vibration under high load
        assert rows["natural_frequency_hz"].is_monotonic_decreasing
    stiff = ok.set_index(["load_n", "stiffness_nm_per_deg"])["natural_frequency_hz"]
    assert stiff[(5.0, 0.1)] > stiff[(5.0, 0.05)]
    infeasible = table[table.status != "ok"]
    assert list(infeasible.load_n) == [15.0] and "infeasible" in infeasible.status.iloc[0]
    fig = PC.frequency_figure(table)
    assert len(fig.axes) == 2


def test_the_dead_time_as_a_pade_approximant():
    plain, delayed = PC.linearize(), PC.linearize(dead_time_order=2)
    assert delayed.nstates == plain.nstates + 4
    np.testing.assert_allclose(ct.dcgain(delayed), ct.dcgain(plain), rtol=1e-9, atol=1e-15)
    assert PC.arm_mode(delayed) == pytest.approx(PC.arm_mode(plain), rel=1e-9)


def test_bad_operating_points_and_a_missing_python_control(monkeypatch):
    with pytest.raises(ParameterError, match="net torque"):
        PC.operating_point(pressures_kpa=(100.0, 100.0))
    op = PC.operating_point()
    balanced = PC.operating_point(pressures_kpa=(op.p_flexor / 1e3, op.p_extensor / 1e3))
    assert balanced.p_flexor == pytest.approx(op.p_flexor)
    with pytest.raises(ParameterError, match="angle_deg = 150"):
        PC.operating_point(angle_deg=150.0)
    with pytest.raises(ParameterError, match="brake_damping"):
        PC.linearize(brake_damping=-1.0)
    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(ImportError, match=r"pip install 'pamarm\[control\]'"):
        PC.linearize()
