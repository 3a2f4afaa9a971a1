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

The drivers are pure compiled functions of a flat parameter vector ``dp`` and a mutable state
``ds`` so that the simulation kernel calls them in place of its coil update.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from pamarm._jit import jit
from pamarm.params import BrakeParams, ParameterError

DRIVER_VOLTAGE, DRIVER_CURRENT = 0, 1
DRIVER_IDS = {"voltage": DRIVER_VOLTAGE, "current": DRIVER_CURRENT}

# driver parameter vector
(DP_MODE, DP_RESISTANCE, DP_SUPPLY, DP_KP, DP_KI, DP_RATED_CURRENT, DP_YIELD_SPAN, DP_DECAY_COIL,
 DP_DECAY_ELECTRIC, DP_DT) = range(10)
DP_SIZE = 10
# driver state vector: coil current [A], integrator of the PI loop [V]
DS_CURRENT, DS_INTEGRAL = 0, 1
DS_SIZE = 2


def driver_vector(brake: BrakeParams, dt: float) -> np.ndarray:
    """Pack the drive of ``brake`` for an integration step ``dt``.

    Raises :class:`ParameterError` if the current loop's proportional gain makes the sampled loop
    unstable at this step (the loop gain per step must stay below 2).
    """
    dp = np.zeros(DP_SIZE)
    dp[DP_MODE] = DRIVER_IDS[brake.driver]
    dp[DP_RESISTANCE] = brake.coil_resistance
    dp[DP_SUPPLY] = brake.supply_voltage
    dp[DP_KP] = brake.current_gain_p
    dp[DP_KI] = brake.current_gain_i
    dp[DP_RATED_CURRENT] = brake.rated_current
    dp[DP_YIELD_SPAN] = brake.max_torque - brake.off_torque
    dp[DP_DECAY_COIL] = math.exp(-dt / brake.coil_time_constant)
    decay = math.exp(-dt * brake.coil_resistance / brake.coil_inductance)
    dp[DP_DECAY_ELECTRIC] = decay
    dp[DP_DT] = dt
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
    return dp


@functools.lru_cache(maxsize=64)
def nominal_time_constant(brake: BrakeParams) -> float:
    """Small-signal time constant of the drive [s]: τ_c for the voltage drive; for the current
    driver the 63 % time of a small (5 %) command step, simulated finely (about L/(R + K_p) while
    the integral gain is small)."""
    if brake.driver == "voltage":
        return brake.coil_time_constant
    dt = min(1e-5, brake.coil_inductance / (brake.coil_resistance + brake.current_gain_p) / 20.0)
    tau = response_times(brake, dt, duration=0.2, level=0.05)["rise_63_s"]
    return tau if math.isfinite(tau) and tau > 0 else brake.coil_inductance / brake.coil_resistance


@jit(inline="always")
def driver_step(dp, ds, yield_torque, yield_cmd):
    """Advance the drive by one step with the yield command held; returns the new yield torque."""
    if dp[DP_MODE] == DRIVER_VOLTAGE:
        return yield_cmd + (yield_torque - yield_cmd) * dp[DP_DECAY_COIL]
    span = dp[DP_YIELD_SPAN]
    rated = dp[DP_RATED_CURRENT]
    resistance = dp[DP_RESISTANCE]
    supply = dp[DP_SUPPLY]
    reference = rated * min(max(yield_cmd / span, 0.0), 1.0)
    current = ds[DS_CURRENT]
    error = reference - current
    unsaturated = resistance * reference + dp[DP_KP] * error + ds[DS_INTEGRAL]
    voltage = min(max(unsaturated, -supply), supply)
    if voltage == unsaturated or (unsaturated > supply and error < 0.0) or (unsaturated < -supply and error > 0.0):
        ds[DS_INTEGRAL] = min(max(ds[DS_INTEGRAL] + dp[DP_KI] * error * dp[DP_DT], -supply), supply)
    # exact R-L update for the held voltage: i -> v/R + (i − v/R) exp(−R dt/L)
    steady = voltage / resistance
    current = steady + (current - steady) * dp[DP_DECAY_ELECTRIC]
    ds[DS_CURRENT] = current
    return span * min(abs(current) / rated, 1.0)


@jit
def _step_response(dp, ds, command, n):
    out = np.empty(n + 1)
    y = 0.0
    out[0] = y
    for k in range(n):
        y = driver_step(dp, ds, y, command[k])
        out[k + 1] = y
    return out


def step_response(brake: BrakeParams, dt: float, duration: float = 0.2, level: float = 1.0):
    """The yield torque's response to a command step from 0 to ``level``·(T_max − T_off) at t = 0 and
    back to 0 at ``duration``/2. Returns (time, yield torque, command) arrays."""
    dp = driver_vector(brake, dt)
    n = int(round(duration / dt))
    span = brake.max_torque - brake.off_torque
    command = np.zeros(n)
    command[: n // 2] = level * span
    ds = np.zeros(DS_SIZE)
    y = _step_response(dp, ds, command, n)
    t = np.arange(n + 1) * dt
    return t, y, np.append(command, 0.0)


def response_times(brake: BrakeParams, dt: float, duration: float = 0.2, level: float = 1.0) -> dict[str, float]:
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
