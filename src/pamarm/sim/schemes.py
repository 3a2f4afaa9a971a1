"""Fixed-step schemes: how the plant advances between control samples with its inputs held.

Both schemes keep what the plant needs from any integrator (model_spec §6.1, §16.4):

* the MR brake as an implicit Coulomb velocity projection (Moreau time-stepping,
  :func:`pamarm.models.brake.coulomb_projection`): a stuck arm holds with ω = 0 exactly, a sliding
  one never chatters, and the brake's torque never has the sign of the new velocity;
* the valve lag as an exact exponential update for the held input; the coil lag (or the current
  driver) stepped by :func:`pamarm.models.driver.driver_step`;
* the work of every torque accumulated so that the brake's work never increases.

``euler`` (first order; the only scheme before version 0.2, kept bit for bit): semi-implicit
Euler for the arm — ω⁺ from the projection of ω + dt(τ_m + τ_g + τ_d)/I with the capacity at the
step's start, θ⁺ = θ + dt ω⁺ — and explicit Euler for the chamber pressures with the volume rate
at ω⁺. Work is τ ω⁺ dt, so the brake's power −T|ω⁺| is never positive.

``midpoint`` (second order): a Moreau–Verlet step. Half a step of position and of the chamber
pressures (explicit), the valve and the coil to the half step; the muscle model at that midpoint;
ω⁺ from the projection of ω(1 − k) + dt(τ_m + τ_g)/I over (1 + k), k = dt c_j/(2I) (trapezoidal
joint damping, so the effective inertia of the projection is I(1 + k)) with the mid-step capacity;
θ⁺ = θ_mid + dt ω⁺/2; the pressures by the midpoint rule with the volume rate at (ω + ω⁺)/2. The
discrete kinetic energy then changes by exactly Σ τ Δθ, so the work of each torque is τ Δθ; the
brake's is clipped at zero in a step where the velocity reverses (its one implicit torque acted in
both directions there, and the clipped part, of order dt², stays in the energy residual). The end
stops are plastic: an arm that would pass one stops on it, and the stop's work is the energy the
impact takes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from pamarm._jit import jit
from pamarm.models.arm import gravity_torque_sin, potential_energy, rotate, turned_to
from pamarm.models.brake import coulomb_projection
from pamarm.models.driver import DRIVER_VOLTAGE, driver_step
from pamarm.models.pneumatics import first_order_update
from pamarm.sim.model import PlantState, Torques, Work, chamber_rate, muscle_sample_trig, state_sample, valve_flow

EULER, MIDPOINT = 0, 1
#: ``sim.scheme`` names to the codes the compiled code branches on
SCHEME_IDS = {"euler": EULER, "midpoint": MIDPOINT}


@jit
def euler_step(plant, driver, s, held, m, work):
    """One first-order step (see the module docstring); ``m`` is the muscle model at ``s``.
    Returns (new state, torques of the step, work)."""
    dt = plant.dt
    inertia = plant.inertia
    tau_muscle = plant.pulley_radius * (m.force_flexor - m.force_extensor)
    tau_gravity = gravity_torque_sin(m.sin_theta, plant.gravity_moment)
    tau_damping = -plant.joint_damping * s.omega
    omega_free = s.omega + dt * (tau_muscle + tau_gravity + tau_damping) / inertia
    capacity = plant.off_torque + s.yield_torque
    omega_new, tau_brake = coulomb_projection(omega_free, capacity, plant.viscous_coefficient, inertia, dt)
    # hard end stops: the projection removes the velocity that would cross a limit
    tau_stop = 0.0
    theta_new = s.theta + dt * omega_new
    if theta_new > plant.angle_max and omega_new > 0.0:
        limited = max((plant.angle_max - s.theta) / dt, 0.0)
        tau_stop = inertia * (limited - omega_new) / dt
        omega_new = limited
        theta_new = s.theta + dt * omega_new
    elif theta_new < plant.angle_min and omega_new < 0.0:
        limited = min((plant.angle_min - s.theta) / dt, 0.0)
        tau_stop = inertia * (limited - omega_new) / dt
        omega_new = limited
        theta_new = s.theta + dt * omega_new
    mdot1 = valve_flow(plant, s.p_valve_flexor, s.p_flexor)
    mdot2 = valve_flow(plant, s.p_valve_extensor, s.p_extensor)
    xdot = plant.pulley_radius * omega_new
    p1_new = s.p_flexor + dt * chamber_rate(plant, s.p_flexor, m.volume_flexor, m.slope_flexor, xdot, mdot1)
    p2_new = s.p_extensor + dt * chamber_rate(plant, s.p_extensor, m.volume_extensor, m.slope_extensor, -xdot, mdot2)
    pv1_new = first_order_update(s.p_valve_flexor, held.valve_flexor, plant.decay_valve)
    pv2_new = first_order_update(s.p_valve_extensor, held.valve_extensor, plant.decay_valve)
    yield_new, ds = driver_step(driver, s.driver, s.yield_torque, held.yield_command)
    sin_new, cos_new = turned_to(m.sin_theta, m.cos_theta, s.theta, theta_new)
    # the stop changes ω impulsively from ω_pre = ω⁺ − dt τ_s/I to ω⁺: its work is the kinetic
    # energy it removes, ½I(ω⁺² − ω_pre²) = τ_s dt (ω⁺ + ω_pre)/2
    work = Work(work.muscle + tau_muscle * omega_new * dt, work.brake + tau_brake * omega_new * dt,
                work.damping + tau_damping * omega_new * dt,
                work.stop + tau_stop * (omega_new - 0.5 * dt * tau_stop / inertia) * dt)
    return (PlantState(theta_new, omega_new, p1_new, p2_new, pv1_new, pv2_new, yield_new, ds, sin_new, cos_new),
            Torques(tau_muscle, tau_brake, tau_damping, tau_gravity, tau_stop), work)


class Stage(NamedTuple):
    """One midpoint stage's outcome: the state at its end (velocity before any event handling),
    the torques, the work increments, and where in the stage an event happened (1.0: none)."""

    state: PlantState
    torques: Torques
    muscle_work: float
    brake_work: float
    damping_work: float
    stop_work: float
    event: float  # fraction of the stage at which the velocity reached zero or the arm a stop
    at_stop: float  # the stop the arm reached (NaN: none)


@jit
def midpoint_stage(plant, table, h, s, held, m, yield_mid, decay_half, decay_full):
    """A second-order stage of length ``h`` from ``s`` (``m``: the muscle model at ``s``) with the
    brake capacity T_off + ``yield_mid`` and the valve decays exp(−h/(2τ_v)), exp(−h/τ_v). The yield
    torque and driver of the result are left as in ``s`` (the caller steps the drive)."""
    radius = plant.pulley_radius
    inertia = plant.inertia
    # half a stage: position and chamber pressures explicit, valve outlets exact
    xdot = radius * s.omega
    rate1 = chamber_rate(plant, s.p_flexor, m.volume_flexor, m.slope_flexor, xdot,
                         valve_flow(plant, s.p_valve_flexor, s.p_flexor))
    rate2 = chamber_rate(plant, s.p_extensor, m.volume_extensor, m.slope_extensor, -xdot,
                         valve_flow(plant, s.p_valve_extensor, s.p_extensor))
    theta_mid = s.theta + 0.5 * h * s.omega
    p1_mid = s.p_flexor + 0.5 * h * rate1
    p2_mid = s.p_extensor + 0.5 * h * rate2
    pv1_mid = first_order_update(s.p_valve_flexor, held.valve_flexor, decay_half)
    pv2_mid = first_order_update(s.p_valve_extensor, held.valve_extensor, decay_half)
    # the arm: the muscles at the midpoint, trapezoidal damping, the brake projected with the mid capacity
    sin_mid, cos_mid = rotate(m.sin_theta, m.cos_theta, s.theta, 0.5 * h * s.omega)
    mm = muscle_sample_trig(plant, table, theta_mid, p1_mid, p2_mid, sin_mid, cos_mid)
    tau_muscle = radius * (mm.force_flexor - mm.force_extensor)
    tau_gravity = gravity_torque_sin(sin_mid, plant.gravity_moment)
    k = 0.5 * h * plant.joint_damping / inertia
    omega_free = (s.omega * (1.0 - k) + h * (tau_muscle + tau_gravity) / inertia) / (1.0 + k)
    capacity = plant.off_torque + yield_mid
    effective_inertia = inertia * (1.0 + k)
    omega_new, tau_brake = coulomb_projection(omega_free, capacity, plant.viscous_coefficient, effective_inertia, h)
    theta_new = theta_mid + 0.5 * h * omega_new
    # events: the velocity reaches zero inside the stage (the arm stops, sticks or turns back), or
    # the arm reaches a stop; estimated on the motion the stage would have had without the event
    stopping = 1.0
    if s.omega != 0.0 and omega_new * s.omega <= 0.0:
        # sliding on against the motion (Coulomb opposing it) until the velocity crosses zero
        against = capacity if s.omega > 0.0 else -capacity
        sliding = (omega_free - h * against / effective_inertia) / (1.0 + h * plant.viscous_coefficient / effective_inertia)
        if sliding != s.omega:
            stopping = min(max(s.omega / (s.omega - sliding), 0.0), 1.0)
    limit = math.nan
    if theta_new > plant.angle_max and omega_new > 0.0:
        limit = plant.angle_max
    elif theta_new < plant.angle_min and omega_new < 0.0:
        limit = plant.angle_min
    event = stopping
    at_stop = math.nan
    if not math.isnan(limit):
        reaching = min(max((limit - s.theta) / (theta_new - s.theta), 0.0), 1.0)
        if reaching <= stopping:  # the stop comes first
            event = reaching
            at_stop = limit
    # the chambers by the midpoint rule, with the mean rate (θ⁺ − θ)/h = (ω + ω⁺)/2
    omega_mean = (theta_new - s.theta) / h
    xdot_mid = radius * omega_mean
    p1_new = s.p_flexor + h * chamber_rate(plant, p1_mid, mm.volume_flexor, mm.slope_flexor, xdot_mid,
                                           valve_flow(plant, pv1_mid, p1_mid))
    p2_new = s.p_extensor + h * chamber_rate(plant, p2_mid, mm.volume_extensor, mm.slope_extensor, -xdot_mid,
                                             valve_flow(plant, pv2_mid, p2_mid))
    pv1_new = first_order_update(s.p_valve_flexor, held.valve_flexor, decay_full)
    pv2_new = first_order_update(s.p_valve_extensor, held.valve_extensor, decay_full)
    tau_damping = -plant.joint_damping * omega_mean
    # work: I(ω⁺ − ω) = h Σ τ and Δθ = h (ω + ω⁺)/2, so the kinetic energy changes by Σ τ Δθ
    dtheta = theta_new - s.theta
    sin_new, cos_new = turned_to(m.sin_theta, m.cos_theta, s.theta, theta_new)
    state = PlantState(theta_new, omega_new, p1_new, p2_new, pv1_new, pv2_new, s.yield_torque, s.driver, sin_new,
                       cos_new)
    return Stage(state, Torques(tau_muscle, tau_brake, tau_damping, tau_gravity, 0.0), tau_muscle * dtheta,
                 tau_brake * dtheta, tau_damping * dtheta, 0.0, event, at_stop)


@jit
def _at_rest(plant, stage, at_stop, s_before):
    """``stage`` ended at an event: the arm at rest there (on the stop ``at_stop`` if it reached
    one), with the energy the stop took as its work (what the kinetic and potential energy and the
    other torques leave)."""
    st = stage.state
    theta = st.theta if math.isnan(at_stop) else at_stop
    sin_t, cos_t = turned_to(st.sin_theta, st.cos_theta, st.theta, theta)
    state = PlantState(theta, 0.0, st.p_flexor, st.p_extensor, st.p_valve_flexor, st.p_valve_extensor,
                       st.yield_torque, st.driver, sin_t, cos_t)
    dtheta = theta - s_before.theta
    muscle_work = stage.torques.muscle * dtheta
    brake_work = min(stage.torques.brake * dtheta, 0.0)
    damping_work = stage.torques.damping * dtheta
    stop_work = 0.0
    if not math.isnan(at_stop):
        stop_work = (-0.5 * plant.inertia * s_before.omega * s_before.omega
                     + potential_energy(theta, plant.gravity_moment) - potential_energy(s_before.theta, plant.gravity_moment)
                     - muscle_work - brake_work - damping_work)
    return state, muscle_work, brake_work, damping_work, stop_work


@jit
def midpoint_step(plant, driver, drive_substeps, table, s, held, m, work):
    """One second-order step (see the module docstring); ``m`` is the muscle model at ``s``. The
    driver takes ``drive_substeps`` steps of its own per half step. A step in which the velocity
    reaches zero or the arm a stop is split there: a stage to the event (the arm at rest, on the stop
    if it reached one) and a stage from rest for the rest of the step, so the event is not smeared
    over the step. Returns (new state, torques of the step, work)."""
    h = plant.dt
    yield_mid, ds = s.yield_torque, s.driver
    if driver.mode == DRIVER_VOLTAGE and drive_substeps == 1:  # the usual drive, without the loops' overhead
        yield_mid, ds = driver_step(driver, ds, yield_mid, held.yield_command)
        yield_end, ds = driver_step(driver, ds, yield_mid, held.yield_command)
    else:
        for _ in range(drive_substeps):
            yield_mid, ds = driver_step(driver, ds, yield_mid, held.yield_command)
        yield_end = yield_mid
        for _ in range(drive_substeps):
            yield_end, ds = driver_step(driver, ds, yield_end, held.yield_command)
    stage = midpoint_stage(plant, table, h, s, held, m, yield_mid, plant.decay_valve_half, plant.decay_valve)
    if stage.event >= 1.0:
        st = stage.state
        state = PlantState(st.theta, st.omega, st.p_flexor, st.p_extensor, st.p_valve_flexor, st.p_valve_extensor,
                           yield_end, ds, st.sin_theta, st.cos_theta)
        return state, stage.torques, Work(work.muscle + stage.muscle_work, work.brake + min(stage.brake_work, 0.0),
                                          work.damping + stage.damping_work, work.stop)
    return midpoint_split(plant, table, s, held, m, work, stage, yield_mid, yield_end, ds)


@jit(forceinline=False)
def midpoint_split(plant, table, s, held, m, work, stage, yield_mid, yield_end, ds):
    """The rest of :func:`midpoint_step` when its trial ``stage`` found an event (a function of its
    own, not inlined: it runs in a few steps of a run)."""
    h = plant.dt
    # the event at t + h1: a stage to it, the arm at rest there, then a stage for the rest of the step
    h1 = stage.event * h
    h2 = h - h1
    tau_v = plant.valve_time_constant
    if h1 > 0.0:
        first = midpoint_stage(plant, table, h1, s, held, m, yield_mid, math.exp(-0.5 * h1 / tau_v),
                               math.exp(-h1 / tau_v))
    else:
        first = stage
    rest, w_m1, w_b1, w_d1, w_s1 = _at_rest(plant, first, stage.at_stop, s)
    torques = first.torques
    if h1 <= 0.0:  # the event at the very start: the brake or the stop takes the little motion there was
        theta_rest = s.theta if math.isnan(stage.at_stop) else stage.at_stop
        sin_r, cos_r = turned_to(s.sin_theta, s.cos_theta, s.theta, theta_rest)
        rest = PlantState(theta_rest, 0.0, s.p_flexor, s.p_extensor, s.p_valve_flexor, s.p_valve_extensor,
                          s.yield_torque, s.driver, sin_r, cos_r)
        w_m1 = w_b1 = w_d1 = w_s1 = 0.0
        if math.isnan(stage.at_stop):
            w_b1 = -0.5 * plant.inertia * s.omega * s.omega
        else:
            w_s1 = (-0.5 * plant.inertia * s.omega * s.omega + potential_energy(rest.theta, plant.gravity_moment)
                    - potential_energy(s.theta, plant.gravity_moment))
    second = midpoint_stage(plant, table, h2, rest, held, state_sample(plant, table, rest), yield_mid,
                            math.exp(-0.5 * h2 / tau_v), math.exp(-h2 / tau_v))
    st = second.state
    theta, omega, w_s2 = st.theta, st.omega, 0.0
    dtheta2 = st.theta - rest.theta
    w_b2 = min(second.brake_work, 0.0)
    hold = 0.0
    if not math.isnan(second.at_stop):  # pressed into the stop it rests on: it stays there
        hold = -plant.inertia * st.omega / h2
        theta, omega = second.at_stop, 0.0
        dtheta2 = theta - rest.theta
        w_b2 = min(second.torques.brake * dtheta2, 0.0)
        w_s2 = (potential_energy(theta, plant.gravity_moment) - potential_energy(rest.theta, plant.gravity_moment)
                - (second.torques.muscle + second.torques.damping) * dtheta2 - w_b2)
    sin_t, cos_t = turned_to(st.sin_theta, st.cos_theta, st.theta, theta)
    state = PlantState(theta, omega, st.p_flexor, st.p_extensor, st.p_valve_flexor, st.p_valve_extensor, yield_end, ds,
                       sin_t, cos_t)
    # the step's torques as impulses averaged over it (the stop's: the momentum it removed)
    a1, a2 = h1 / h, h2 / h
    tau_stop = a2 * hold + ((-plant.inertia * s.omega / h) if not math.isnan(stage.at_stop) else 0.0)
    torques = Torques(a1 * torques.muscle + a2 * second.torques.muscle, a1 * torques.brake + a2 * second.torques.brake,
                      a1 * torques.damping + a2 * second.torques.damping,
                      a1 * torques.gravity + a2 * second.torques.gravity, tau_stop)
    work = Work(work.muscle + w_m1 + second.torques.muscle * dtheta2, work.brake + w_b1 + w_b2,
                work.damping + w_d1 + second.torques.damping * dtheta2, work.stop + w_s1 + w_s2)
    return state, torques, work


@jit
def advance(scheme, plant, driver, drive_substeps, table, s, held, n_steps, m, work):
    """``n_steps`` steps of ``scheme`` with the inputs held; ``m`` is the muscle model at ``s``.
    Returns (new state, torques of the first step, work)."""
    first = Torques(0.0, 0.0, 0.0, 0.0, 0.0)
    for j in range(n_steps):
        if j > 0:
            m = state_sample(plant, table, s)
        if scheme == MIDPOINT:
            s, torques, work = midpoint_step(plant, driver, drive_substeps, table, s, held, m, work)
        else:
            s, torques, work = euler_step(plant, driver, s, held, m, work)
        if j == 0:
            first = torques
    return s, first, work
