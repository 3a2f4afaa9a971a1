"""Replay: the plant driven by recorded commands instead of its controllers.

A log of a run (``pamarm simulate --out``'s ``timeseries.csv``, ``pamarm run``'s ``run.csv`` or a
rig's own CSV) holds, at every control sample, the commands that were issued: the two pressure
commands and the brake command voltage. :func:`replay` feeds them to the plant sample by sample,
each held until the next, from the initial state the rig defines, through the same control tick
(:mod:`pamarm.sim.tick`: status, sensors, dead-time ring, valve clip, drive map, row) and the same
scheme (:mod:`pamarm.sim.schemes`) as :func:`pamarm.sim.engine.simulate`; only the brake law and
the pressure feed-forward are replaced by the recorded columns. Replaying a noise-free run with
the rig that made it reproduces its angle to the CSV's precision (docs/identify.md).

This is the building block of identification (:mod:`pamarm.identify`): the model's answer to
"what would the rig have done with exactly these commands".
"""

from __future__ import annotations

import math
import time as _time

import numpy as np

from pamarm._jit import call, jit
from pamarm.control.laws import LawOutput
from pamarm.metrics import NO_BALANCE, NO_BRAKE, NO_STEP, add_balance, add_brake, add_step
from pamarm.models.arm import potential_energy
from pamarm.models.sensors import NO_NOISE
from pamarm.sim import signals as S
from pamarm.sim.kernel import run_metrics
from pamarm.sim.model import NO_WORK, initial_state, state_sample
from pamarm.sim.schemes import advance
from pamarm.sim.status import STATUS_OK
from pamarm.sim.tick import apply_commands, check_status, record_row, row_energy, sample_torques, sense

#: Columns of the commands array: gauge pressure commands [Pa], brake command [V], and what the
#: law recorded beside them (its torque command [N m], latch, W_k and W_e [J]; NaN when unknown).
CMD_FLEXOR, CMD_EXTENSOR, CMD_VOLTAGE, CMD_TORQUE, CMD_ACTIVE, CMD_KINETIC, CMD_ELASTIC = range(7)
COMMAND_COLUMNS = 7


@jit
def replay_kernel(plant, driver, drive_substeps, table, map_voltage, map_yield, commands, steps_per_period,
                  delay_periods, p_initial, scheme, ring, out, task):
    """Run ``commands.shape[0] - 1`` control periods with the recorded commands (one row per
    control sample, columns :data:`CMD_FLEXOR`...) held over each; otherwise as
    :func:`pamarm.sim.kernel.simulate_kernel` (noise-free sensors). Returns (status, rows, steps,
    metrics).

    The second half of the loop's body (advance, record, score) repeats the kernel's on purpose: a
    shared helper passing the output array along made the kernel's hot loop 3-6 % slower in three
    paired runs (on a loaded machine), and the kernel is the one every study runs."""
    n_periods = commands.shape[0] - 1
    record = out.shape[0] > 0
    target, initial, band = task
    state = initial_state(plant, p_initial[0], p_initial[1])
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
        sample = state_sample(plant, table, state)
        frame = sense(plant, state, sample, NO_NOISE, previous_angle, velocity_mode)
        previous_angle = frame.angle
        p1 = commands[k, 0]
        p2 = commands[k, 1]
        law_out = LawOutput(commands[k, 2], commands[k, 3], commands[k, 4], commands[k, 5], commands[k, 6])
        held, slot = apply_commands(plant, ring, slot, delay_periods, p1, p2, law_out.voltage, map_voltage, map_yield)
        n_steps = steps_per_period if k < n_periods else 1
        new_state, step_torques, new_work = advance(scheme, plant, driver, drive_substeps, table, state, held,
                                                    n_steps, sample, work)
        torques = sample_torques(plant, state, sample, step_torques)
        energy = row_energy(plant, state, sample, work, energy0)
        if record:
            record_row(out, k, plant, state, sample, law_out, p1, p2, torques, work, energy, frame.angle)
        step_sums = add_step(step_sums, k * plant.sample_period, state.theta, target, initial, band)
        brake_sums = add_brake(brake_sums, torques.brake, law_out.torque, law_out.voltage, work.brake)
        balance_sums = add_balance(balance_sums, energy[0], energy[1], energy[2])
        rows = k + 1
        if k == n_periods:
            break
        state, work = new_state, new_work
        steps += n_steps
    return status, rows, steps, run_metrics(rows, step_sums, brake_sums, balance_sums, target, initial)


def commands_array(p_cmd_flexor, p_cmd_extensor, brake_cmd, torque_cmd=None, active=None, kinetic=None,
                   elastic=None) -> np.ndarray:
    """The commands array of :func:`replay_kernel` from per-sample columns (SI; None: NaN)."""
    n = len(p_cmd_flexor)
    out = np.full((n, COMMAND_COLUMNS), np.nan)
    for j, col in enumerate((p_cmd_flexor, p_cmd_extensor, brake_cmd, torque_cmd, active, kinetic, elastic)):
        if col is not None:
            out[:, j] = col
    return out


def replay_rows(setup, commands: np.ndarray, out: np.ndarray | None = None):
    """Replay ``commands`` on the plant of ``setup`` (a :class:`~pamarm.sim.setup.Setup`):
    (status, rows, steps, out, metrics)."""
    commands = np.ascontiguousarray(commands, dtype=float)
    if commands.ndim != 2 or commands.shape[1] != COMMAND_COLUMNS or commands.shape[0] < 1:
        raise ValueError(f"commands: expected an array of shape (samples, {COMMAND_COLUMNS})")
    if out is None:
        out = np.empty((commands.shape[0], S.N_SIGNALS))
    status, rows, steps, metrics = call(
        replay_kernel, setup.plant, setup.driver, setup.drive_substeps, setup.packed_table, setup.map_voltage,
        setup.map_yield, commands, setup.steps_per_period, setup.delay_periods, setup.p_initial, setup.scheme,
        setup.ring(), out, setup.task)
    return int(status), int(rows), int(steps), out, metrics


def replay(rig, commands: np.ndarray, *, throw: bool = True, source: str | None = None):
    """Replay ``commands`` (a :func:`commands_array`) on ``rig``: a
    :class:`~pamarm.sim.result.SimulationResult` whose ``law`` is ``"replay"``. The rig's brake law
    and ``sim.duration`` play no part (the log's length does); the fixed-step integrator is used
    (the reference solver has no recorded-input mode)."""
    from pamarm.sim.result import finish_run
    from pamarm.sim.setup import Setup

    setup = Setup(rig, "none")
    setup.law = "replay"
    start = _time.perf_counter()
    status, rows, steps, data, metrics = replay_rows(setup, commands)
    elapsed = _time.perf_counter() - start
    result = finish_run(rig, setup, status, data[:rows], metrics, throw=throw,
                        stats={"steps": steps, "control_samples": rows, "kernel_seconds": elapsed},
                        provenance={"law": "replay", "inputs": source})
    return result
