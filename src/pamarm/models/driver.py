"""Brake drivers: how the command becomes yield torque (model_spec §7; the paper's future work).

Two drivers, selected by ``brake.driver``:

* ``voltage`` — the plain drive of the paper: the yield torque follows its command through the
  coil's first-order lag, T_y' = (T_y,cmd − T_y)/τ_c (exact exponential update for a held input).
* ``current`` — a current-controlled driver: feed-forward R·i* plus a PI loop on the coil
  current of an R–L coil, L di/dt = v − R i, with the coil voltage limited to ±V_s (the supply).
  Because V_s is well above the R·I_rated the steady state needs, the loop over-excites the coil
  when the command steps and drives it negatively to switch off. (The feed-forward carries the
  steady state, so the integrator only trims and leaves no slow tail after a saturated step.) The current reference is
  i* = I_rated·T_y,cmd/(T_max − T_off) and the yield torque is (T_max − T_off)·min(|i|/I_rated, 1)
  (linear in the current up to the rated current; the field lag beyond the coil is neglected).
  The integrator stops while the voltage is saturated in the direction of the error
  (anti-windup).

The drivers are pure compiled functions of a parameter record (:class:`Driver`) and a state record
(:class:`DriverState`), both passed by value, so that every integrator steps the drive the same way.
The driver steps at its own step ``Driver.dt``, which the integrator chooses (the integration step,
or a fraction of it).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from pamarm._jit import jit
from pamarm.errors import ParameterError

DRIVER_VOLTAGE, DRIVER_CURRENT = 0, 1
DRIVER_IDS = {"voltage": DRIVER_VOLTAGE, "current": DRIVER_CURRENT}


class Driver(NamedTuple):
    """The brake drive for a driver step ``dt`` (SI)."""

    mode: int  # DRIVER_VOLTAGE or DRIVER_CURRENT
    resistance: float  # R [ohm]
    supply: float  # V_s [V]
    gain_p: float  # K_p [V/A]
    gain_i: float  # K_i [V/(A s)]
    rated_current: float  # I_rated [A]
    yield_span: float  # T_max - T_off [N m]
    coil_time_constant: float  # tau_c of the voltage drive [s]
    decay_coil: float  # exp(-dt/tau_c)
    decay_electric: float  # exp(-dt R/L)
    dt: float  # the driver's step [s]


class DriverState(NamedTuple):
    """The current driver's memory: coil current [A] and the PI loop's integrator [V]."""

    current: float
    integral: float


DRIVER_AT_REST = DriverState(0.0, 0.0)


def driver_record(brake, dt: float) -> Driver:
    """The drive of ``brake`` (a :class:`~pamarm.params.BrakeParams`) for a driver step ``dt``.

    Raises :class:`ParameterError` if the current loop's proportional gain makes the sampled loop
    unstable at this step (the loop gain per step must stay below 2).
    """
    decay = math.exp(-dt * brake.coil_resistance / brake.coil_inductance)
    if brake.driver == "current":
        # i_{k+1} = a i_k + (1 − a) v_k / R with v_k = K_p (i* − i_k): stable while a − (1 − a) K_p/R > −1
        limit = brake.coil_resistance * (1.0 + decay) / (1.0 - decay)
        if brake.current_gain_p >= limit:
            raise ParameterError(
                f"brake.current_gain_p = {brake.current_gain_p:g} V/A is outside the allowed range [0, {limit:.4g}) V/A "
                f"for sim.dt = {dt:g} s (the sampled current loop would be unstable)"
            )
        if brake.supply_voltage < brake.coil_resistance * brake.rated_current:
            raise ParameterError(
                f"brake.supply_voltage = {brake.supply_voltage:g} V is below R I_rated = "
                f"{brake.coil_resistance * brake.rated_current:g} V: the driver cannot reach the rated current"
            )
    return Driver(
        mode=DRIVER_IDS[brake.driver],
        resistance=brake.coil_resistance,
        supply=brake.supply_voltage,
        gain_p=brake.current_gain_p,
        gain_i=brake.current_gain_i,
        rated_current=brake.rated_current,
        yield_span=brake.max_torque - brake.off_torque,
        coil_time_constant=brake.coil_time_constant,
        decay_coil=math.exp(-dt / brake.coil_time_constant),
        decay_electric=decay,
        dt=dt,
    )


@functools.lru_cache(maxsize=64)
def nominal_time_constant(brake) -> float:
    """Small-signal time constant of the drive [s]: τ_c for the voltage drive; for the current
    driver the 63 % time of a small (5 %) command step, simulated finely (about L/(R + K_p) while
    the integral gain is small)."""
    if brake.driver == "voltage":
        return brake.coil_time_constant
    dt = min(1e-5, brake.coil_inductance / (brake.coil_resistance + brake.current_gain_p) / 20.0)
    tau = response_times(brake, dt, duration=0.2, level=0.05)["rise_63_s"]
    return tau if math.isfinite(tau) and tau > 0 else brake.coil_inductance / brake.coil_resistance


@jit
def driver_step(d, ds, yield_torque, yield_cmd):
    """Advance the drive by one driver step with the yield command held: (new yield torque, new
    :class:`DriverState`)."""
    if d.mode == DRIVER_VOLTAGE:
        return yield_cmd + (yield_torque - yield_cmd) * d.decay_coil, ds
    span = d.yield_span
    rated = d.rated_current
    resistance = d.resistance
    supply = d.supply
    reference = rated * min(max(yield_cmd / span, 0.0), 1.0)
    current = ds.current
    integral = ds.integral
    error = reference - current
    unsaturated = resistance * reference + d.gain_p * error + integral
    voltage = min(max(unsaturated, -supply), supply)
    if voltage == unsaturated or (unsaturated > supply and error < 0.0) or (unsaturated < -supply and error > 0.0):
        integral = min(max(integral + d.gain_i * error * d.dt, -supply), supply)
    # exact R-L update for the held voltage: i -> v/R + (i − v/R) exp(−R dt/L)
    steady = voltage / resistance
    current = steady + (current - steady) * d.decay_electric
    return span * min(abs(current) / rated, 1.0), DriverState(current, integral)


@jit
def _step_response(d, command, n):
    out = np.empty(n + 1)
    y = 0.0
    ds = DRIVER_AT_REST
    out[0] = y
    for k in range(n):
        y, ds = driver_step(d, ds, y, command[k])
        out[k + 1] = y
    return out


def step_response(brake, dt: float, duration: float = 0.2, level: float = 1.0):
    """The yield torque's response to a command step from 0 to ``level``·(T_max − T_off) at t = 0 and
    back to 0 at ``duration``/2. Returns (time, yield torque, command) arrays."""
    d = driver_record(brake, dt)
    n = int(round(duration / dt))
    span = brake.max_torque - brake.off_torque
    command = np.zeros(n)
    command[: n // 2] = level * span
    y = _step_response(d, command, n)
    t = np.arange(n + 1) * dt
    return t, y, np.append(command, 0.0)


def response_times(brake, dt: float, duration: float = 0.2, level: float = 1.0) -> dict[str, float]:
    """63 % rise time after the switch-on step and 63 % fall time after the switch-off [s]."""
    t, y, cmd = step_response(brake, dt, duration, level)
    half = len(cmd) // 2
    target = level * (brake.max_torque - brake.off_torque)

    def first(mask, start, level_value):
        idx = np.nonzero(mask[start:])[0]
        if idx.size == 0:
            return math.nan
        i = start + int(idx[0])
        # linear interpolation between samples i-1 and i; the step acts from sample start-1
        return float(t[i - 1] + (t[i] - t[i - 1]) * _fraction(y[i - 1], y[i], level_value) - t[start - 1])

    on_level = 0.632 * target
    rise = first(y >= on_level, 1, on_level)
    off_level = (1.0 - 0.632) * y[half]
    fall = first(y <= off_level, half + 1, off_level)
    return {"rise_63_s": rise, "fall_63_s": fall, "level_nm": float(target)}


def _fraction(y0: float, y1: float, level: float) -> float:
    if y1 == y0:
        return 1.0
    return min(max((level - y0) / (y1 - y0), 0.0), 1.0)
