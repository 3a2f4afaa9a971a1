"""The control tick: what happens at every control sample, on every path that runs the rig.

The fixed-step kernel (:mod:`pamarm.sim.kernel`), the reference solver (:mod:`pamarm.sim.reference`)
and the runtime's simulated rig (:mod:`pamarm.runtime.plant`) all run these functions at each
control sample; only what happens between samples (the integrator, or real time) differs:

1. :func:`check_status` — stop on a non-finite state, a chamber at zero absolute pressure or an
   angle outside the end stops;
2. :func:`sense` — the sensor frame of the state (:func:`pamarm.models.sensors.measure`);
3. the controllers — the brake law (:func:`pamarm.control.laws.brake_law_step`); the pressure
   controller is feed-forward, its command a step held from t = 0;
4. :func:`apply_commands` — the valve dead time as a ring of control samples, the valve's clip to
   [0, P_max] and the coil's drive map: the inputs held until the next sample;
5. :func:`record_row` — one row of every recorded signal (:mod:`pamarm.sim.signals`).
"""

from __future__ import annotations

import numpy as np

from pamarm._jit import jit
from pamarm.models.arm import gravity_torque_sin, potential_energy_cos
from pamarm.models.brake import interp_map
from pamarm.models.sensors import measure
from pamarm.sim.model import Held, Torques, state_is_finite
from pamarm.sim.signals import COL
from pamarm.sim.status import STATUS_ANGLE, STATUS_NONFINITE, STATUS_OK, STATUS_PRESSURE

#: how far beyond an end stop the angle may be (rounding) before the run is stopped [rad]
ANGLE_TOLERANCE = 1e-9


@jit
def check_status(plant, state):
    """The status code of ``state``: OK, or what makes it unusable."""
    if not state_is_finite(state):
        return STATUS_NONFINITE
    if state.p_flexor <= 0.0 or state.p_extensor <= 0.0:
        return STATUS_PRESSURE
    if state.theta < plant.angle_min - ANGLE_TOLERANCE or state.theta > plant.angle_max + ANGLE_TOLERANCE:
        return STATUS_ANGLE
    return STATUS_OK


@jit
def sense(plant, state, sample, draws, previous_angle, velocity_mode):
    """The :class:`~pamarm.models.sensors.Frame` of ``state``; ``sample`` is its
    :class:`~pamarm.sim.model.MuscleSample` (the load cells read the muscle forces), ``draws`` the
    sample's :class:`~pamarm.models.sensors.NoiseDraws`."""
    patm = plant.atmospheric_pressure
    return measure(state.theta, state.omega, sample.force_flexor, sample.force_extensor, state.p_flexor - patm,
                   state.p_extensor - patm, plant.encoder_resolution, velocity_mode, previous_angle,
                   plant.sample_period, draws, plant.angle_noise, plant.force_noise, plant.pressure_noise)


def command_ring(delay_periods: int, p_flexor: float, p_extensor: float) -> np.ndarray:
    """The dead-time ring: ``delay_periods + 1`` control samples of gauge pressure commands, all
    the initial ones."""
    ring = np.empty((delay_periods + 1, 2))
    ring[:, 0] = p_flexor
    ring[:, 1] = p_extensor
    return ring


@jit
def apply_commands(plant, ring, slot, delay_periods, p_cmd_flexor, p_cmd_extensor, voltage, map_voltage, map_yield):
    """Issue this sample's commands: (:class:`~pamarm.sim.model.Held` inputs, next slot).

    The ring holds the last ``delay_periods + 1`` pressure commands: this sample's goes into
    ``slot``, the valves get the one issued ``delay_periods`` samples ago (the next slot; counters
    instead of integer division, which is slow), clipped to [0, P_max] and made absolute; the coil
    is driven towards the yield torque the drive map gives the voltage.
    """
    ring[slot, 0] = p_cmd_flexor
    ring[slot, 1] = p_cmd_extensor
    late = slot + 1 if slot < delay_periods else 0
    patm = plant.atmospheric_pressure
    pmax = plant.max_pressure
    held = Held(patm + min(max(ring[late, 0], 0.0), pmax), patm + min(max(ring[late, 1], 0.0), pmax),
                interp_map(voltage, map_voltage, map_yield))
    return held, late


@jit
def sample_torques(plant, state, sample, step):
    """The torques recorded at a control sample: those of the muscles, gravity and damping at the
    sample's state, and those of the brake and the end stops over the step that starts there (an
    implicit step applies them as one impulse, with no value at an instant)."""
    return Torques(plant.pulley_radius * (sample.force_flexor - sample.force_extensor), step.brake,
                   -plant.joint_damping * state.omega, gravity_torque_sin(sample.sin_theta, plant.gravity_moment),
                   step.stop)


@jit
def row_energy(plant, state, sample, work, energy0):
    """(kinetic, potential, balance residual) of ``state`` (``sample``: its
    :class:`~pamarm.sim.model.MuscleSample`) with ``work`` done so far [J]: the residual is kinetic
    + potential − initial − the work of every torque."""
    kinetic = 0.5 * plant.inertia * state.omega * state.omega
    potential = potential_energy_cos(sample.cos_theta, plant.gravity_moment)
    return kinetic, potential, kinetic + potential - energy0 - (work.muscle + work.brake + work.damping + work.stop)


@jit
def record_row(out, k, plant, state, sample, law_out, p_cmd_flexor, p_cmd_extensor, torques, work, energy,
               angle_measured):
    """Write control sample ``k`` into row ``k`` of ``out``: the state, the commands, the law's
    outputs, the torques (:func:`sample_torques`), energies (:func:`row_energy`) and work so far."""
    patm = plant.atmospheric_pressure
    kinetic, potential, residual = energy
    out[k, COL.time] = k * plant.sample_period
    out[k, COL.theta] = state.theta
    out[k, COL.omega] = state.omega
    out[k, COL.p_flexor] = state.p_flexor - patm
    out[k, COL.p_extensor] = state.p_extensor - patm
    out[k, COL.p_valve_flexor] = state.p_valve_flexor - patm
    out[k, COL.p_valve_extensor] = state.p_valve_extensor - patm
    out[k, COL.p_cmd_flexor] = p_cmd_flexor
    out[k, COL.p_cmd_extensor] = p_cmd_extensor
    out[k, COL.f_flexor] = sample.force_flexor
    out[k, COL.f_extensor] = sample.force_extensor
    out[k, COL.brake_cmd] = law_out.voltage
    out[k, COL.brake_torque_cmd] = law_out.torque
    out[k, COL.brake_capacity] = plant.off_torque + state.yield_torque
    out[k, COL.tau_muscle] = torques.muscle
    out[k, COL.tau_brake] = torques.brake
    out[k, COL.tau_damping] = torques.damping
    out[k, COL.tau_gravity] = torques.gravity
    out[k, COL.tau_stop] = torques.stop
    out[k, COL.kinetic_energy] = kinetic
    out[k, COL.potential_energy] = potential
    out[k, COL.elastic_energy] = law_out.elastic_energy
    out[k, COL.vibration_energy] = law_out.kinetic_energy + law_out.elastic_energy
    out[k, COL.work_muscle] = work.muscle
    out[k, COL.work_brake] = work.brake
    out[k, COL.work_damping] = work.damping
    out[k, COL.work_stop] = work.stop
    out[k, COL.energy_residual] = residual
    out[k, COL.brake_active] = law_out.active
    out[k, COL.angle_measured] = angle_measured
