"""The fixed-step simulation kernel: the whole rig with the controller ticking at its own period.

At every control sample the kernel runs the control tick (:mod:`pamarm.sim.tick`: status,
sensors, brake law, dead-time ring, clip, drive map, row), then advances the plant to the next
sample with the inputs held, by the scheme ``sim.scheme`` (:mod:`pamarm.sim.schemes`). At the end
it scores the run (:mod:`pamarm.metrics`) as it records each sample, so a run costs one pass; a
sweep, which keeps only the metrics, gives it no rows to record at all.

The kernel is compiled with numba (cached on disk) and is plain Python with ``PAMARM_NOJIT=1``.

Speed (docs/performance.md): parameters, state, sensor frame and law records are named tuples,
passed by value, and every compiled helper is inlined by LLVM (:mod:`pamarm._jit`), so the loop
makes no calls: it holds no array but the muscle table, the drive map, the noise, the dead-time
ring and the output.
"""

import math

from pamarm._jit import jit
from pamarm.control.laws import INITIAL_STATE, brake_law_command, with_voltage
from pamarm.metrics import (NO_BALANCE, NO_BRAKE, NO_STEP, Metrics, _balance_pass, _brake_pass, _step_pass, add_balance,
                            add_brake, add_step, balance_result, brake_result, step_result)
from pamarm.models.arm import potential_energy
from pamarm.models.sensors import NO_NOISE, NoiseDraws
from pamarm.sim.model import NO_WORK, initial_state, state_sample
from pamarm.sim.schemes import advance
from pamarm.sim.signals import COL
from pamarm.sim.status import STATUS_OK
from pamarm.sim.tick import apply_commands, check_status, record_row, row_energy, sample_torques, sense


@jit(entry=True)
def rows_metrics(out, rows, target, initial, band):
    """The :class:`~pamarm.metrics.Metrics` of the first ``rows`` recorded rows (NaN for fewer than
    two), by the same accumulators the kernel updates as it runs."""
    if rows < 2:
        return Metrics(math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                       math.nan, math.nan, math.nan, math.nan, math.nan)
    d = out[:rows]
    jv, je, e2, overshoot, settling, rise, t90, final, final_error = _step_pass(d[:, COL.time], d[:, COL.theta],
                                                                                target, initial, band)
    peak, peak_cmd, energy, rms = _brake_pass(d[:, COL.tau_brake], d[:, COL.brake_torque_cmd], d[:, COL.brake_cmd],
                                              d[:, COL.work_brake])
    ratio = _balance_pass(d[:, COL.kinetic_energy], d[:, COL.potential_energy], d[:, COL.energy_residual])
    return Metrics(jv, je, e2, overshoot, settling, rise, t90, final, final_error, peak, peak_cmd, energy, rms, ratio)


@jit(entry=True)
def simulate_kernel(plant, driver, drive_substeps, table, map_voltage, map_yield, law_id, law_fn, law_params, noise,
                    n_periods, steps_per_period, delay_periods, p_initial, p_target, scheme, ring, out, task):
    """Run ``n_periods`` control periods and score them. ``p_initial``, ``p_target``: (flexor,
    extensor) gauge pressures; ``ring``: the dead-time ring, filled with ``p_initial``; ``task``:
    (target, initial angle, settling band) for the metrics; ``out``: one row per control sample
    (n_periods + 1 rows, see :mod:`pamarm.sim.signals`), or no rows to keep only the metrics.
    Returns (status, rows, steps taken, metrics); the metrics are NaN for fewer than two rows."""
    record = out.shape[0] > 0
    target, initial, band = task
    state = initial_state(plant, p_initial[0], p_initial[1])
    law_state = INITIAL_STATE
    velocity_mode = int(plant.velocity_mode)
    previous_angle = math.nan
    work = NO_WORK
    energy0 = potential_energy(state.theta, plant.gravity_moment)
    step_sums, brake_sums, balance_sums = NO_STEP, NO_BRAKE, NO_BALANCE
    status = STATUS_OK
    steps = 0
    rows = 0
    slot = 0
    for k in range(n_periods + 1):
        status = check_status(plant, state)
        if status != STATUS_OK:
            break
        # --- control sample: sensors, controller, held outputs ---
        sample = state_sample(plant, table, state)
        if noise.shape[0] > 0:  # read here, not in a helper: an array passed on costs a reference count
            draws = NoiseDraws(noise[k, 0], noise[k, 1], noise[k, 2], noise[k, 3], noise[k, 4])
        else:
            draws = NO_NOISE
        frame = sense(plant, state, sample, draws, previous_angle, velocity_mode)
        previous_angle = frame.angle
        yield_cmd, law_out, law_state = brake_law_command(law_id, law_fn, law_params, law_state, frame)
        law_out = with_voltage(yield_cmd, law_out, map_voltage, map_yield)
        held, slot = apply_commands(plant, ring, slot, delay_periods, p_target[0], p_target[1], law_out.voltage,
                                    map_voltage, map_yield)
        # --- the plant to the next sample (the last row only reports the torques of a step from it) ---
        n_steps = steps_per_period if k < n_periods else 1
        new_state, step_torques, new_work = advance(scheme, plant, driver, drive_substeps, table, state, held,
                                                    n_steps, sample, work)
        torques = sample_torques(plant, state, sample, step_torques)
        energy = row_energy(plant, state, sample, work, energy0)
        if record:
            record_row(out, k, plant, state, sample, law_out, p_target[0], p_target[1], torques, work, energy,
                       frame.angle)
        step_sums = add_step(step_sums, k * plant.sample_period, state.theta, target, initial, band)
        brake_sums = add_brake(brake_sums, torques.brake, law_out.torque, law_out.voltage, work.brake)
        balance_sums = add_balance(balance_sums, energy[0], energy[1], energy[2])
        rows = k + 1
        if k == n_periods:
            break
        state, work = new_state, new_work
        steps += n_steps
    return status, rows, steps, run_metrics(rows, step_sums, brake_sums, balance_sums, target, initial)


@jit
def run_metrics(rows, step_sums, brake_sums, balance_sums, target, initial):
    """The :class:`~pamarm.metrics.Metrics` of a run from the sums its loop kept (NaN for fewer
    than two rows); shared by every kernel's loop (:mod:`pamarm.sim.replay`)."""
    if rows < 2:
        return Metrics(math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                       math.nan, math.nan, math.nan, math.nan, math.nan)
    jv, je, e2, overshoot, settling, rise, t90, final, final_error = step_result(step_sums, target, initial)
    peak, peak_cmd, brake_energy, rms = brake_result(brake_sums)
    return Metrics(jv, je, e2, overshoot, settling, rise, t90, final, final_error, peak, peak_cmd, brake_energy, rms,
                   balance_result(balance_sums))
