"""The rig's plant as the compiled paths see it: named records passed by value, and the plant's
functions of them (model_spec §2-§7).

:class:`Plant` holds the rig's plant parameters (SI, packed once per run by
:func:`plant_record`), :class:`PlantState` the integrated state, :class:`MuscleSample` the muscle
model evaluated at a state; :class:`Held` the inputs held over a control period, :class:`Torques`
and :class:`Work` what a step applies and accumulates. Every function here is compiled with numba
(and inlined into its callers, see :mod:`pamarm._jit`) and is plain Python with ``PAMARM_NOJIT=1``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from pamarm._jit import jit
from pamarm.models.arm import contractions
from pamarm.models.driver import DRIVER_AT_REST, DriverState
from pamarm.models.muscle import muscle_state
from pamarm.models.pneumatics import chamber_pressure_rate_fast, flow_constants, iso6358_mass_flow_fast


class Plant(NamedTuple):
    """Plant parameters of a rig (SI; pressures absolute unless named gauge)."""

    dt: float  # integration step [s]
    sample_period: float  # controller period [s]
    inertia: float  # I [kg m²]
    gravity_moment: float  # M2 g l'G + m_L g l [N m]
    joint_damping: float  # c_j [N m s/rad]
    pulley_radius: float  # r [m]
    neutral_contraction: float  # x_n / l_tot
    neutral_angle: float  # θ_n [rad]
    total_length: float  # l_tot [m]
    muscles_per_side: float  # n_p
    fibre_stiffness: float  # k_f [N/m]
    eps_min: float  # the muscle table's range and 1/step
    eps_max: float
    inv_step: float
    angle_min: float  # end stops [rad]
    angle_max: float
    critical_ratio: float  # b
    laminar_ratio: float  # β_lam
    polytropic_index: float  # n
    atmospheric_pressure: float  # [Pa]
    valve_time_constant: float  # τ_v [s]
    decay_valve: float  # exp(−dt/τ_v)
    decay_valve_half: float  # exp(−dt/(2 τ_v))
    dead_volume: float  # per side [m³]
    max_pressure: float  # gauge [Pa]
    off_torque: float  # T_off [N m]
    viscous_coefficient: float  # c_v [N m s/rad]
    initial_angle: float  # θ0 [rad]
    encoder_resolution: float  # [rad]
    velocity_mode: float  # 0: true rate, 1: backward difference
    angle_noise: float  # standard deviations of the sensor noise
    force_noise: float
    pressure_noise: float
    flow_coefficient: float  # ISO 6358 C ρ0 sqrt(T0/T) [kg/(s Pa)] (pamarm.models.pneumatics.flow_constants)
    inverse_subsonic_span: float  # 1/(1 − b)
    laminar_slope: float  # φ(β_lam)/(1 − β_lam)
    gas_rt: float  # R T [J/kg]
    initial_sin: float  # sin θ0, cos θ0 (the carried sin and cos of PlantState start from these)
    initial_cos: float


class PlantState(NamedTuple):
    """The integrated state: angle, rate, chamber and valve-outlet pressures (absolute), yield
    torque and the brake driver's state; and sin θ and cos θ, carried with the angle.

    A step turns sin θ and cos θ to its new angle (:func:`pamarm.models.arm.turned_to`: a few
    multiplications for a turn of up to 0.01 rad, the library's sin and cos of the new angle for a
    larger one) instead of calling the library at every control sample; the carried values stay
    within a few units in the last place of sin θ and cos θ (``tests/test_engine.py``)."""

    theta: float
    omega: float
    p_flexor: float
    p_extensor: float
    p_valve_flexor: float
    p_valve_extensor: float
    yield_torque: float
    driver: DriverState
    sin_theta: float
    cos_theta: float


class MuscleSample(NamedTuple):
    """Both sides' muscle model at one state: forces [N], volumes with dead volume [m³], dV/dx [m²];
    and sin θ, cos θ of its angle (gravity's torque and potential energy)."""

    force_flexor: float
    force_extensor: float
    volume_flexor: float
    volume_extensor: float
    slope_flexor: float
    slope_extensor: float
    sin_theta: float
    cos_theta: float


class Held(NamedTuple):
    """Inputs held over a control period: valve inputs (absolute, delayed and clipped) [Pa] and the
    yield torque the coil is driven towards [N m]."""

    valve_flexor: float
    valve_extensor: float
    yield_command: float


class Torques(NamedTuple):
    """Torques on the arm over a step [N m], signed as applied, positive lifting."""

    muscle: float
    brake: float
    damping: float
    gravity: float
    stop: float


class Work(NamedTuple):
    """Work done on the arm so far [J]."""

    muscle: float
    brake: float
    damping: float
    stop: float


NO_WORK = Work(0.0, 0.0, 0.0, 0.0)


def plant_record(rig, table) -> Plant:
    """Pack the rig's plant parameters (a :class:`~pamarm.params.Rig`, and its muscle table)."""
    m, a, pn, b, s = rig.muscle, rig.arm, rig.pneumatics, rig.brake, rig.sensors
    dt = rig.sim.dt
    coefficient, inverse_span, laminar_slope = flow_constants(
        pn.sonic_conductance, pn.critical_pressure_ratio, pn.laminar_ratio, pn.reference_density,
        pn.reference_temperature, pn.gas_temperature)
    return Plant(
        dt=dt,
        sample_period=rig.controller.sample_period,
        inertia=rig.inertia,
        gravity_moment=rig.gravity_moment,
        joint_damping=a.joint_damping,
        pulley_radius=a.pulley_radius,
        neutral_contraction=a.neutral_contraction,
        neutral_angle=a.neutral_angle,
        total_length=m.total_length,
        muscles_per_side=float(m.muscles_per_side),
        fibre_stiffness=m.fibre_stiffness,
        eps_min=table.eps_min,
        eps_max=table.eps_max,
        inv_step=(table.n - 1) / (table.eps_max - table.eps_min),
        angle_min=a.angle_min,
        angle_max=a.angle_max,
        critical_ratio=pn.critical_pressure_ratio,
        laminar_ratio=pn.laminar_ratio,
        polytropic_index=pn.polytropic_index,
        atmospheric_pressure=pn.atmospheric_pressure,
        valve_time_constant=pn.valve_time_constant,
        decay_valve=math.exp(-dt / pn.valve_time_constant),
        decay_valve_half=math.exp(-0.5 * dt / pn.valve_time_constant),
        dead_volume=pn.dead_volume,
        max_pressure=pn.max_pressure,
        off_torque=b.off_torque,
        viscous_coefficient=b.viscous_coefficient,
        initial_angle=rig.task.initial_angle,
        encoder_resolution=s.encoder_resolution,
        velocity_mode=0.0 if s.velocity == "true" else 1.0,
        angle_noise=s.angle_noise,
        force_noise=s.force_noise,
        pressure_noise=s.pressure_noise,
        flow_coefficient=coefficient,
        inverse_subsonic_span=inverse_span,
        laminar_slope=laminar_slope,
        gas_rt=pn.gas_constant * pn.gas_temperature,
        initial_sin=math.sin(rig.task.initial_angle),
        initial_cos=math.cos(rig.task.initial_angle),
    )


@jit
def initial_state(plant, p_flexor_gauge, p_extensor_gauge):
    """At rest at the initial angle, chambers and valve outlets at the initial pressures, brake off."""
    p1 = plant.atmospheric_pressure + p_flexor_gauge
    p2 = plant.atmospheric_pressure + p_extensor_gauge
    return PlantState(plant.initial_angle, 0.0, p1, p2, p1, p2, 0.0, DRIVER_AT_REST, plant.initial_sin,
                      plant.initial_cos)


@jit
def state_sample(plant, table, s):
    """The :class:`MuscleSample` of state ``s``, with the sin θ and cos θ that it carries."""
    return muscle_sample_trig(plant, table, s.theta, s.p_flexor, s.p_extensor, s.sin_theta, s.cos_theta)


@jit
def muscle_sample(plant, table, theta, p_flexor, p_extensor):
    """The :class:`MuscleSample` at angle θ and absolute chamber pressures (model_spec §2, §3)."""
    return muscle_sample_trig(plant, table, theta, p_flexor, p_extensor, math.sin(theta), math.cos(theta))


@jit
def muscle_sample_trig(plant, table, theta, p_flexor, p_extensor, sin_theta, cos_theta):
    """:func:`muscle_sample` with sin θ and cos θ given (a step near a sample rotates them,
    :func:`pamarm.models.arm.rotate`)."""
    e1, e2 = contractions(theta, plant.neutral_contraction, plant.pulley_radius, plant.neutral_angle,
                          plant.total_length)
    patm = plant.atmospheric_pressure
    f1, v1, a1, _ = muscle_state(table, plant.eps_min, plant.eps_max, plant.inv_step, plant.fibre_stiffness,
                                 plant.total_length, plant.muscles_per_side, p_flexor - patm, e1)
    f2, v2, a2, _ = muscle_state(table, plant.eps_min, plant.eps_max, plant.inv_step, plant.fibre_stiffness,
                                 plant.total_length, plant.muscles_per_side, p_extensor - patm, e2)
    return MuscleSample(f1, f2, v1 + plant.dead_volume, v2 + plant.dead_volume, a1, a2, sin_theta, cos_theta)


@jit
def valve_flow(plant, p_source, p_chamber):
    """ISO 6358 mass flow from a valve outlet into its chamber [kg/s] (model_spec §5)."""
    return iso6358_mass_flow_fast(p_source, p_chamber, plant.flow_coefficient, plant.critical_ratio,
                                  plant.laminar_ratio, plant.inverse_subsonic_span, plant.laminar_slope)


@jit
def chamber_rate(plant, pressure, volume, slope, contraction_rate, mass_flow):
    """dP/dt of one chamber (polytropic, model_spec §5)."""
    return chamber_pressure_rate_fast(pressure, volume, slope, contraction_rate, mass_flow, plant.polytropic_index,
                                      plant.gas_rt)


@jit
def state_is_finite(s):
    """Whether every integrated value of ``s`` is finite: x − x is 0 for a finite x and NaN for an
    infinite or NaN one, so one test of the sum of the seven differences (which cannot overflow)
    replaces seven tests and their branches."""
    return math.isfinite((s.theta - s.theta) + (s.omega - s.omega) + (s.p_flexor - s.p_flexor)
                         + (s.p_extensor - s.p_extensor) + (s.p_valve_flexor - s.p_valve_flexor)
                         + (s.p_valve_extensor - s.p_valve_extensor) + (s.yield_torque - s.yield_torque))
