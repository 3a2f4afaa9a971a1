"""The rig stepped from outside, one action at a time, for many copies in one compiled call.

A learning environment (:mod:`pamarm.envs`) owns the controller: it gives the commands of each
control sample and reads the sensors back. This module steps a batch of copies of the plant (one
row each) exactly as :func:`pamarm.sim.kernel.simulate_kernel` steps one run: at every control
sample the control tick of :mod:`pamarm.sim.tick` (dead-time ring, valve clip, drive map, status
check, sensors) and the rig's fixed-step scheme (:func:`pamarm.sim.schemes.advance`) between
samples; only the brake law and the pressure controller are replaced by the commands given.

A row's state lives in plain arrays (the batch's), so that any number of copies step in one call
with no Python in between: :data:`STATE_FIELDS` are the columns of the state array. Each row may
carry its own load (inertia and gravity moment, :func:`with_load`), target and commands.

Each call advances every row that is not ``fresh`` by ``samples_per_action`` control samples with
its commands held, accumulates the step metrics of :mod:`pamarm.metrics` (J_v = Σ|Δθ| and
J_e = ∫|θd − θ| dt by the trapezoid rule, with the same expressions and in the same order as
:func:`pamarm.metrics.add_step`, so that a run's totals equal the kernel's), and senses the last
sample; a ``fresh`` row (just reset by the caller) is only sensed.
"""

from __future__ import annotations

from pamarm._jit import NOJIT, entry_point, jit
from pamarm.models.sensors import NO_NOISE, NoiseDraws
from pamarm.models.driver import DriverState
from pamarm.sim.model import Plant, PlantState, Work, state_sample
from pamarm.sim.schemes import advance
from pamarm.sim.status import STATUS_OK
from pamarm.sim.tick import apply_commands, check_status, sense

#: Columns of a batch's state array: :class:`~pamarm.sim.model.PlantState`, the driver's flattened.
STATE_FIELDS = ("theta", "omega", "p_flexor", "p_extensor", "p_valve_flexor", "p_valve_extensor", "yield_torque",
                "driver_current", "driver_integral", "sin_theta", "cos_theta")
N_STATE = len(STATE_FIELDS)
#: Columns of the per-row totals: J_v [rad], J_e [rad s], the coil's Joule energy [J].
TOTAL_FIELDS = ("speed_integral_rad", "difference_area_rad_s", "coil_energy_j")
#: Columns of an episode trace (one row per control sample, as the kernel records them): the angle,
#: the brake torque of the step from the sample, the yield torque commanded, the voltage and the
#: brake's work so far; what :func:`pamarm.metrics.step_metrics` and ``brake_metrics`` read.
TRACE_FIELDS = ("theta", "tau_brake", "brake_torque_cmd", "brake_cmd", "work_brake")


def with_load(plant, inertia, gravity_moment):
    """``plant`` with a load's inertia [kg m²] and gravity moment [N m] (the two plant fields the
    load changes)."""
    return plant._replace(inertia=inertia, gravity_moment=gravity_moment)


if not NOJIT:
    from numba.extending import overload

    @overload(with_load, jit_options={"forceinline": True})
    def _compiled_with_load(plant, inertia, gravity_moment):
        """The compiled ``_replace``: the record written out field by field from :class:`Plant`."""
        names = {"inertia": "inertia", "gravity_moment": "gravity_moment"}
        fields = ", ".join(names.get(f, f"plant.{f}") for f in Plant._fields)
        scope = {"Plant": Plant}
        exec(f"def replace(plant, inertia, gravity_moment):\n    return Plant({fields})\n", scope)
        return scope["replace"]


@jit
def unpack_state(rows, i):
    r = rows[i]
    return PlantState(r[0], r[1], r[2], r[3], r[4], r[5], r[6], DriverState(r[7], r[8]), r[9], r[10])


@jit
def store_state(rows, i, s):
    rows[i, 0] = s.theta
    rows[i, 1] = s.omega
    rows[i, 2] = s.p_flexor
    rows[i, 3] = s.p_extensor
    rows[i, 4] = s.p_valve_flexor
    rows[i, 5] = s.p_valve_extensor
    rows[i, 6] = s.yield_torque
    rows[i, 7] = s.driver.current
    rows[i, 8] = s.driver.integral
    rows[i, 9] = s.sin_theta
    rows[i, 10] = s.cos_theta


@jit
def _draws(noise, i, j):
    if noise.shape[0] == 0:
        return NO_NOISE
    return NoiseDraws(noise[i, j, 0], noise[i, j, 1], noise[i, j, 2], noise[i, j, 3], noise[i, j, 4])


@jit
def _record(trace, i, k, theta, tau_brake, torque_cmd, voltage, work_brake):
    if trace.shape[1] > k:
        trace[i, k, 0] = theta
        trace[i, k, 1] = tau_brake
        trace[i, k, 2] = torque_cmd
        trace[i, k, 3] = voltage
        trace[i, k, 4] = work_brake


@jit
def step_rows(scheme, plant, driver, drive_substeps, table, map_voltage, map_yield, delay_periods, steps_per_period,
              samples_per_action, horizon, state, load, target, ring, slot, sample, previous_angle, work, totals,
              commands, fresh, noise, frames, status, trace):
    """Advance every row of a batch by one action (see the module docstring).

    ``state``: (rows, :data:`N_STATE`); ``load``: (rows, 2) inertia and gravity moment; ``target``:
    θd of each row [rad]; ``ring``: (rows, delay + 1, 2) the dead-time rings; ``slot``, ``sample``:
    each row's ring slot and control samples done; ``previous_angle``: the last encoder reading
    (NaN before the first); ``work``: (rows, 4) the work of the muscles, brake, damping and stops so
    far; ``totals``: (rows, 3) :data:`TOTAL_FIELDS` so far; ``commands``: (rows, 3) the flexor and
    extensor pressure commands (gauge) [Pa] and the brake voltage [V], held over the action;
    ``fresh``: rows only to be sensed; ``noise``: (rows, samples_per_action, 5) standard normal
    draws of the sensor noise, or (0, 0, 0) for none. Writes ``frames`` (rows, 6), the sensor frame
    of each row's last sample, and ``status`` (rows,), the plant's status there; ``trace``
    (rows, horizon + 1, 5) records each control sample of a row (:data:`TRACE_FIELDS`), or nothing
    with no columns of samples. A row stops early at a failed status or at ``horizon`` samples.
    """
    velocity_mode = int(plant.velocity_mode)
    period = plant.sample_period
    coil_scale = driver.rated_current / driver.yield_span if driver.yield_span > 0.0 else 0.0
    for i in range(state.shape[0]):
        p = with_load(plant, load[i, 0], load[i, 1])
        s = unpack_state(state, i)
        code = STATUS_OK
        if not fresh[i]:
            w = Work(work[i, 0], work[i, 1], work[i, 2], work[i, 3])
            theta_d = target[i]
            speed, area, coil = totals[i, 0], totals[i, 1], totals[i, 2]
            for j in range(samples_per_action):
                k = sample[i]
                if k >= horizon:
                    break
                m = state_sample(p, table, s)
                if j > 0:  # the sensors read every sample (a velocity by difference needs each reading)
                    previous_angle[i] = sense(p, s, m, _draws(noise, i, j - 1), previous_angle[i],
                                              velocity_mode).angle
                held, slot[i] = apply_commands(p, ring[i], slot[i], delay_periods, commands[i, 0], commands[i, 1],
                                               commands[i, 2], map_voltage, map_yield)
                new_s, torques, new_w = advance(scheme, p, driver, drive_substeps, table, s, held, steps_per_period,
                                                m, w)
                _record(trace, i, k, s.theta, torques.brake, held.yield_command, commands[i, 2], w.brake)
                # the step metrics' increments, as pamarm.metrics.add_step takes them
                d = (k + 1) * period - k * period
                speed += abs(new_s.theta - s.theta)
                area += d * (abs(theta_d - new_s.theta) + abs(theta_d - s.theta)) / 2.0
                current = coil_scale * held.yield_command
                coil += driver.resistance * current * current * d
                s, w = new_s, new_w
                sample[i] = k + 1
                code = check_status(p, s)
                if code != STATUS_OK:
                    break
            totals[i, 0], totals[i, 1], totals[i, 2] = speed, area, coil
            work[i, 0], work[i, 1], work[i, 2], work[i, 3] = w.muscle, w.brake, w.damping, w.stop
            store_state(state, i, s)
            if code == STATUS_OK and sample[i] == horizon and trace.shape[1] > horizon:
                # the last sample's row, with the torque of a step from it under the held commands
                # (the kernel's last row has that of its law's last command)
                m = state_sample(p, table, s)
                ring_copy = ring[i].copy()
                held, _ = apply_commands(p, ring_copy, slot[i], delay_periods, commands[i, 0], commands[i, 1],
                                         commands[i, 2], map_voltage, map_yield)
                _, torques, _ = advance(scheme, p, driver, drive_substeps, table, s, held, 1, m, w)
                _record(trace, i, horizon, s.theta, torques.brake, held.yield_command, commands[i, 2], w.brake)
        else:
            code = check_status(p, s)
        status[i] = code
        last = samples_per_action - 1 if not fresh[i] else 0
        m = state_sample(p, table, s)
        frame = sense(p, s, m, _draws(noise, i, last), previous_angle[i], velocity_mode)
        previous_angle[i] = frame.angle
        frames[i, 0] = frame.angle
        frames[i, 1] = frame.velocity
        frames[i, 2] = frame.force_flexor
        frames[i, 3] = frame.force_extensor
        frames[i, 4] = frame.pressure_flexor
        frames[i, 5] = frame.pressure_extensor


def step_rows_entry(args):
    """The compiled :func:`step_rows` for arguments of the types of ``args``: a batch calls it
    directly at every step, without numba's type resolution (its arrays keep their types); plain
    Python with ``PAMARM_NOJIT=1``."""
    return entry_point(step_rows, args)
