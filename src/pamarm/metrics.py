"""Step-response and vibration metrics (model_spec §9, §16.13): pure functions of sampled signals.

They take plain arrays so that a simulated run and a measured one are scored by the same code.
"""

from __future__ import annotations

import math

import numpy as np

DEG = math.pi / 180.0

#: Metric keys of ``pamarm simulate --json`` (with units in the name).
METRIC_KEYS = (
    "speed_integral_rad",
    "difference_area_rad_s",
    "squared_error_rad2_s",
    "overshoot_deg",
    "settling_time_s",
    "rise_time_s",
    "t90_s",
    "final_angle_deg",
    "final_error_deg",
    "peak_brake_torque_nm",
    "peak_brake_command_nm",
    "brake_energy_j",
    "rms_brake_cmd_v",
    "energy_residual_ratio",
)


def speed_integral(theta) -> float:
    """J_v = ∫|θ̇| dt, as the path length Σ|Δθ| of the sampled trajectory [rad] (spec §16.13)."""
    return float(np.sum(np.abs(np.diff(theta))))


def difference_area(time, theta, target) -> float:
    """J_e = ∫|θd − θ| dt by the trapezoid rule [rad·s]."""
    return float(np.trapezoid(np.abs(target - np.asarray(theta)), time))


def squared_error(time, theta, target) -> float:
    """∫(θd − θ)² dt [rad²·s] (the alternative reading of Fig 9's unit, spec §9)."""
    return float(np.trapezoid((target - np.asarray(theta)) ** 2, time))


def crossing_time(time, theta, level) -> float:
    """First time θ reaches ``level`` (rising), linearly interpolated; NaN if never."""
    theta = np.asarray(theta)
    above = np.nonzero(theta >= level)[0]
    if above.size == 0:
        return math.nan
    i = int(above[0])
    if i == 0:
        return float(time[0])
    t0, t1, y0, y1 = time[i - 1], time[i], theta[i - 1], theta[i]
    return float(t0 + (level - y0) / (y1 - y0) * (t1 - t0))


def settling_time(time, theta, target, band) -> float:
    """Earliest time after which |θ − θd| ≤ band holds to the end of the run; NaN if it never does."""
    outside = np.nonzero(np.abs(np.asarray(theta) - target) > band)[0]
    if outside.size == 0:
        return float(time[0])
    last = int(outside[-1])
    if last == len(time) - 1:
        return math.nan
    return float(time[last + 1])


def step_metrics(time, theta, target, initial, band=2.0 * DEG) -> dict[str, float]:
    """Metrics of a step response: J_v, J_e, ∫e², overshoot, settling, 10–90 % rise, t90, final."""
    time = np.asarray(time, dtype=float)
    theta = np.asarray(theta, dtype=float)
    span = target - initial
    t10 = crossing_time(time, (theta - initial) / span, 0.1) if span != 0 else math.nan
    t90 = crossing_time(time, (theta - initial) / span, 0.9) if span != 0 else math.nan
    return {
        "speed_integral_rad": speed_integral(theta),
        "difference_area_rad_s": difference_area(time, theta, target),
        "squared_error_rad2_s": squared_error(time, theta, target),
        "overshoot_deg": float((np.max(theta) - target) / DEG) if span >= 0 else float((target - np.min(theta)) / DEG),
        "settling_time_s": settling_time(time, theta, target, band),
        "rise_time_s": t90 - t10,
        "t90_s": t90,
        "final_angle_deg": float(theta[-1] / DEG),
        "final_error_deg": float((theta[-1] - target) / DEG),
    }


def brake_metrics(time, tau_brake, brake_torque_cmd, brake_cmd, work_brake) -> dict[str, float]:
    """Control cost: peak actual and commanded brake torque, dissipated energy, RMS command."""
    return {
        "peak_brake_torque_nm": float(np.max(np.abs(tau_brake))) if len(tau_brake) else 0.0,
        "peak_brake_command_nm": float(np.max(brake_torque_cmd)) if len(brake_torque_cmd) else 0.0,
        "brake_energy_j": float(-work_brake[-1]) if len(work_brake) else 0.0,
        "rms_brake_cmd_v": float(np.sqrt(np.mean(np.square(brake_cmd)))) if len(brake_cmd) else 0.0,
    }


def energy_residual_ratio(kinetic, potential, residual) -> float:
    """max |balance residual| / peak mechanical energy gained (kinetic + potential − initial)."""
    gained = np.asarray(kinetic) + np.asarray(potential) - potential[0]
    peak = float(np.max(np.abs(gained)))
    if peak <= 0.0:
        return 0.0
    return float(np.max(np.abs(residual)) / peak)
