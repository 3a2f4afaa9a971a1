"""Step-response and vibration metrics (model_spec §9, §16.13): pure functions of sampled signals.

A simulated run and a measured one are scored by the same code: streaming accumulators that take
one sample at a time (compiled), which the simulation kernel updates as it records each control
sample (so a run needs no second pass over its rows) and the functions below run over arrays.

* J_v = Σ|Δθ|, the path length of the sampled trajectory [rad] (spec §16.13);
* J_e = ∫|θd − θ| dt and ∫(θd − θ)² dt by the trapezoid rule;
* overshoot [deg] (above θd for an upward step); settling time: the earliest time after which
  |θ − θd| ≤ band holds to the end (NaN if it never does); 10–90 % rise time and t90 (first
  crossings, linearly interpolated); final angle and error [deg];
* control cost: peak actual and commanded brake torque, dissipated energy −W_b(end), RMS command;
* energy balance: max |residual| / peak mechanical energy gained (kinetic + potential − initial).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pamarm._jit import jit
from pamarm.units import RAD_PER_DEG


class Metrics(NamedTuple):
    """The metrics of ``pamarm simulate --json`` (units in the names)."""

    speed_integral_rad: float
    difference_area_rad_s: float
    squared_error_rad2_s: float
    overshoot_deg: float
    settling_time_s: float
    rise_time_s: float
    t90_s: float
    final_angle_deg: float
    final_error_deg: float
    peak_brake_torque_nm: float
    peak_brake_command_nm: float
    brake_energy_j: float
    rms_brake_cmd_v: float
    energy_residual_ratio: float


#: Metric keys of ``pamarm simulate --json`` (with units in the name).
METRIC_KEYS = Metrics._fields
STEP_KEYS = METRIC_KEYS[:9]
BRAKE_KEYS = METRIC_KEYS[9:13]


class StepSums(NamedTuple):
    """What the step-response metrics need of the samples so far."""

    count: int
    time: float  # of the last sample
    theta: float
    fraction: float  # (θ − θ0)/(θd − θ0) of the last sample
    first_time: float
    speed: float
    area: float
    squared: float
    highest: float
    lowest: float
    outside: bool  # the last sample was outside the settling band
    settling: float
    t10: float
    t90: float


class BrakeSums(NamedTuple):
    count: int
    peak_torque: float
    peak_command: float
    work: float  # of the last sample
    squares: float


class BalanceSums(NamedTuple):
    first_potential: float
    peak_gained: float
    worst_residual: float


NO_STEP = StepSums(0, math.nan, math.nan, math.nan, math.nan, 0.0, 0.0, 0.0, math.nan, math.nan, False, math.nan,
                   math.nan, math.nan)
NO_BRAKE = BrakeSums(0, 0.0, 0.0, 0.0, 0.0)
NO_BALANCE = BalanceSums(math.nan, 0.0, 0.0)


@jit
def _above(value, reference):
    """The larger of two values as NumPy's max takes them: NaN once either is NaN."""
    if math.isnan(reference) or math.isnan(value) or value > reference:
        return value if not math.isnan(reference) else reference
    return reference


@jit
def _crossing(t_prev, y_prev, t, y, level, first):
    """Time at which the fraction reaches ``level`` between two samples (linear)."""
    if first:
        return t
    return t_prev + (level - y_prev) / (y - y_prev) * (t - t_prev)


@jit
def add_step(s, t, theta, target, initial, band):
    """``s`` with the sample (t, θ) of a step from ``initial`` to ``target`` added."""
    span = target - initial
    fraction = (theta - initial) / span if span != 0.0 else math.nan
    first = s.count == 0
    speed, area, squared = s.speed, s.area, s.squared
    if not first:
        d = t - s.time
        speed += abs(theta - s.theta)
        area += d * (abs(target - theta) + abs(target - s.theta)) / 2.0
        squared += d * ((target - theta) ** 2 + (target - s.theta) ** 2) / 2.0
    settling = s.settling
    if s.outside:
        settling = t
    outside = abs(theta - target) > band
    if first and not outside:
        settling = t
    t10, t90 = s.t10, s.t90
    if math.isnan(t10) and fraction >= 0.1:
        t10 = _crossing(s.time, s.fraction, t, fraction, 0.1, first)
    if math.isnan(t90) and fraction >= 0.9:
        t90 = _crossing(s.time, s.fraction, t, fraction, 0.9, first)
    return StepSums(s.count + 1, t, theta, fraction, t if first else s.first_time, speed, area, squared,
                    theta if first else _above(theta, s.highest), theta if first else -_above(-theta, -s.lowest),
                    outside, settling, t10, t90)


@jit
def step_result(s, target, initial):
    """(J_v, J_e, ∫e², overshoot, settling, rise, t90, final angle, final error) of the sums."""
    span = target - initial
    overshoot = (s.highest - target) / RAD_PER_DEG if span >= 0 else (target - s.lowest) / RAD_PER_DEG
    settling = math.nan if s.outside else s.settling
    return (s.speed, s.area, s.squared, overshoot, settling, s.t90 - s.t10, s.t90, s.theta / RAD_PER_DEG,
            (s.theta - target) / RAD_PER_DEG)


@jit
def add_brake(s, tau_brake, torque_command, brake_command, work_brake):
    first = s.count == 0
    peak = abs(tau_brake) if first else _above(abs(tau_brake), s.peak_torque)
    command = torque_command if first else _above(torque_command, s.peak_command)
    return BrakeSums(s.count + 1, peak, command, work_brake, s.squares + brake_command * brake_command)


@jit
def brake_result(s):
    """(peak |τ_b|, peak τm, brake energy, RMS command) of the sums (zeros for no samples)."""
    if s.count == 0:
        return 0.0, 0.0, 0.0, 0.0
    return s.peak_torque, s.peak_command, -s.work, math.sqrt(s.squares / s.count)


@jit
def add_balance(s, kinetic, potential, residual):
    first_potential = potential if math.isnan(s.first_potential) else s.first_potential
    gained = abs(kinetic + potential - first_potential)
    return BalanceSums(first_potential, gained if gained > s.peak_gained else s.peak_gained,
                       _above(abs(residual), s.worst_residual))


@jit
def balance_result(s):
    if s.peak_gained <= 0.0:
        return 0.0
    return s.worst_residual / s.peak_gained


@jit
def _step_pass(time, theta, target, initial, band):
    s = NO_STEP
    for i in range(theta.shape[0]):
        s = add_step(s, time[i], theta[i], target, initial, band)
    return step_result(s, target, initial)


@jit
def _brake_pass(tau_brake, brake_torque_cmd, brake_cmd, work_brake):
    s = NO_BRAKE
    for i in range(tau_brake.shape[0]):
        s = add_brake(s, tau_brake[i], brake_torque_cmd[i], brake_cmd[i], work_brake[i])
    return brake_result(s)


@jit
def _balance_pass(kinetic, potential, residual):
    s = NO_BALANCE
    for i in range(kinetic.shape[0]):
        s = add_balance(s, kinetic[i], potential[i], residual[i])
    return balance_result(s)


def _floats(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


def step_metrics(time, theta, target, initial, band=2.0 * RAD_PER_DEG) -> dict[str, float]:
    """Metrics of a step response (see the module docstring): J_v, J_e, ∫e², overshoot, settling,
    10–90 % rise, t90, final angle and error."""
    values = _step_pass(_floats(time), _floats(theta), float(target), float(initial), float(band))
    return {k: float(v) for k, v in zip(STEP_KEYS, values)}


def brake_metrics(time, tau_brake, brake_torque_cmd, brake_cmd, work_brake) -> dict[str, float]:
    """Control cost: peak actual and commanded brake torque, dissipated energy, RMS command."""
    values = _brake_pass(_floats(tau_brake), _floats(brake_torque_cmd), _floats(brake_cmd), _floats(work_brake))
    return {k: float(v) for k, v in zip(BRAKE_KEYS, values)}


def energy_residual_ratio(kinetic, potential, residual) -> float:
    """max |balance residual| / peak mechanical energy gained (kinetic + potential − initial)."""
    return float(_balance_pass(_floats(kinetic), _floats(potential), _floats(residual)))
