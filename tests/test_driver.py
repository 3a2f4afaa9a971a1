"""Brake drivers: the plain voltage drive's coil lag and the PI current driver (models/driver.py)."""

import math

import numpy as np
import pytest

from pamarm.models.driver import nominal_time_constant, response_times, step_response
from pamarm.params import ParameterError
from pamarm.sim.engine import simulate


def test_voltage_drive_is_the_first_order_coil_lag(rig):
    b = rig.brake
    t = response_times(b, rig.sim.dt)
    assert t["rise_63_s"] == pytest.approx(b.coil_time_constant, rel=0.01)
    assert t["fall_63_s"] == pytest.approx(b.coil_time_constant, rel=0.01)
    time, y, _ = step_response(b, rig.sim.dt, duration=0.2)
    span = b.max_torque - b.off_torque
    # exact exponential: y(t) = span (1 - exp(-t/tau)) before the switch-off
    k = 100
    assert y[k] == pytest.approx(span * (1 - math.exp(-time[k] / b.coil_time_constant)), rel=1e-9)


def test_current_driver_small_signal_time_constant_is_L_over_R_plus_Kp(rig):
    b = rig.replace(brake={"driver": "current"}).brake
    # feed-forward R i* plus proportional feedback: L di/dt = (R + Kp)(i* - i) (+ a slow integral trim)
    assert nominal_time_constant(b) == pytest.approx(b.coil_inductance / (b.coil_resistance + b.current_gain_p), rel=0.05)
    pure_p = rig.replace(brake={"driver": "current", "current_gain_i": 0.0}).brake
    assert nominal_time_constant(pure_p) == pytest.approx(b.coil_inductance / (b.coil_resistance + b.current_gain_p),
                                                          rel=0.01)


def test_current_driver_settles_without_a_slow_tail(rig):
    b = rig.replace(brake={"driver": "current"}).brake
    t, y, _ = step_response(b, rig.sim.dt, duration=0.2)
    span = b.max_torque - b.off_torque
    within = np.abs(y[: len(y) // 2] - span) <= 0.02 * span
    first = int(np.argmax(within))
    assert within[first:].all() and t[first] < 0.01  # inside 2 % within 10 ms and stays there


def test_saturated_current_driver_follows_the_supply_limited_rl_rise(rig):
    b = rig.replace(brake={"driver": "current", "current_gain_p": 500.0, "current_gain_i": 25000.0}).brake
    t = response_times(b, 1e-5)
    # the coil voltage stays at the supply limit until 63 %: i(t) = (Vs/R)(1 - exp(-R t / L))
    tau = b.coil_inductance / b.coil_resistance
    analytic = -tau * math.log(1 - 0.632 * b.rated_current * b.coil_resistance / b.supply_voltage)
    assert t["rise_63_s"] == pytest.approx(analytic, rel=0.01)
    # and off: the driver reverses the coil voltage, -Vs
    analytic_off = -tau * math.log((b.supply_voltage / b.coil_resistance + 0.368 * b.rated_current)
                                   / (b.supply_voltage / b.coil_resistance + b.rated_current))
    assert t["fall_63_s"] == pytest.approx(analytic_off, rel=0.01)


def test_current_driver_is_faster_than_the_plain_drive_and_stays_in_range(rig):
    b = rig.replace(brake={"driver": "current"}).brake
    t = response_times(b, rig.sim.dt)
    assert t["rise_63_s"] < rig.brake.coil_time_constant / 4
    assert t["fall_63_s"] < rig.brake.coil_time_constant / 4
    _, y, _ = step_response(b, rig.sim.dt, duration=0.2)
    assert np.all(y >= 0.0) and np.all(y <= b.max_torque - b.off_torque + 1e-12)
    assert y[-1] < 2e-3 * (b.max_torque - b.off_torque)  # the field is switched off again
    # without over-excitation headroom the current loop cannot beat the coil's own L/R by much
    low = rig.replace(brake={"driver": "current", "supply_voltage": 5.5}).brake
    assert response_times(low, rig.sim.dt)["rise_63_s"] > 0.5 * b.coil_inductance / b.coil_resistance


def test_unstable_current_gain_and_too_low_supply_are_rejected(rig):
    with pytest.raises(ParameterError, match=r"brake\.current_gain_p = 5000 V/A is outside the allowed range"):
        simulate(rig.replace(brake={"driver": "current", "current_gain_p": 5000.0}))
    with pytest.raises(ParameterError, match=r"brake\.supply_voltage = 2 V is below"):
        simulate(rig.replace(brake={"driver": "current", "supply_voltage": 2.0}))


def test_current_driver_in_the_simulation_builds_torque_sooner(rig):
    plain = simulate(rig)
    fast = simulate(rig.replace(brake={"driver": "current"}))
    def first_time(res, level):
        cap = res["brake_capacity"]
        return res.time[np.argmax(cap >= level)]
    # the energy law's command peaks at about 2.8 N m on entering the section; the current driver
    # reaches 2 N m of capacity much sooner after the latch
    latch_plain = plain.time[np.argmax(plain["brake_active"] > 0)]
    latch_fast = fast.time[np.argmax(fast["brake_active"] > 0)]
    assert first_time(fast, 2.0) - latch_fast < 0.5 * (first_time(plain, 2.0) - latch_plain)
    assert fast.metrics["peak_brake_torque_nm"] > plain.metrics["peak_brake_torque_nm"]
    assert fast.metrics["energy_residual_ratio"] < 5e-3
