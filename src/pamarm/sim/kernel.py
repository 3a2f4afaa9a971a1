"""The fixed-step simulation kernel: the whole rig with the controller ticking at its own period.

Scheme (model_spec §16.4), per step of length dt with the controller's outputs held:
1. muscle forces from the current pressures and angle (static model table);
2. implicit Coulomb velocity projection of the brake on ω (§6.1): exact stick, no chatter;
3. θ ← θ + dt ω⁺ (semi-implicit Euler) with hard end stops;
4. chamber pressures explicit, with the volume-rate term using ω⁺;
5. valve lag and coil lag integrated exactly for their held inputs;
the valve dead time is a ring buffer of control samples. The work of every torque is accumulated
with ω⁺, so the brake's power −τ·ω⁺ ≤ 0 holds exactly; the end stops' work is the kinetic energy
their impulse removes.

The kernel is compiled with numba (cached on disk) and is plain Python with ``PAMARM_NOJIT=1``.

Speed (benchmarks/README.md): every helper the loop calls that takes an array is compiled with
``@jit(inline="always")``, so numba inlines it instead of calling it and counting references to
its array arguments at every call; the plant vector comes in as a tuple (:func:`plant_tuple`),
passed by value. A new array-taking helper in the step should be inlined the same way.
"""

import math

import numpy as np

from pamarm._jit import jit
from pamarm.control.laws import OUT_ACTIVE, OUT_ELASTIC, OUT_KINETIC, OUT_SIZE, OUT_TORQUE, OUT_VOLTAGE, brake_law_step
from pamarm.models.arm import contractions, gravity_torque, potential_energy
from pamarm.models.brake import coulomb_projection, interp_map
from pamarm.models.driver import driver_step
from pamarm.models.muscle import muscle_state
from pamarm.models.pneumatics import chamber_pressure_rate, first_order_update, iso6358_mass_flow
from pamarm.models.sensors import FRAME_SIZE, measure
from pamarm.sim import signals as S

# plant parameter vector ------------------------------------------------------------------------
PLANT_FIELDS = (
    "dt", "sample_period", "inertia", "gravity_moment", "joint_damping", "pulley_radius", "neutral_contraction",
    "neutral_angle", "total_length", "muscles_per_side", "fibre_stiffness", "eps_min", "eps_max", "inv_step",
    "angle_min", "angle_max", "conductance", "critical_ratio", "laminar_ratio", "ref_density", "ref_temperature",
    "temperature", "gas_constant", "polytropic_index", "atmospheric_pressure", "valve_time_constant",
    "dead_volume", "max_pressure", "off_torque", "coil_time_constant", "viscous_coefficient", "initial_angle",
    "encoder_resolution", "velocity_mode", "angle_noise", "force_noise", "pressure_noise",
)
PP = {name: i for i, name in enumerate(PLANT_FIELDS)}
PLANT_SIZE = len(PLANT_FIELDS)
(PP_DT, PP_PERIOD, PP_INERTIA, PP_GRAVITY_MOMENT, PP_DAMPING, PP_RADIUS, PP_XN, PP_THETA_N, PP_LTOT, PP_NP, PP_KF,
 PP_EPS_MIN, PP_EPS_MAX, PP_INV_STEP, PP_ANGLE_MIN, PP_ANGLE_MAX, PP_C, PP_B, PP_BETA, PP_RHO0, PP_T0, PP_T, PP_R,
 PP_N, PP_PATM, PP_TAU_V, PP_VDEAD, PP_PMAX, PP_TOFF, PP_TAU_C, PP_CV, PP_THETA0, PP_RES, PP_VEL_MODE,
 PP_ANGLE_NOISE, PP_FORCE_NOISE, PP_PRESSURE_NOISE) = range(PLANT_SIZE)

STATUS_OK, STATUS_NONFINITE, STATUS_PRESSURE, STATUS_ANGLE = 0, 1, 2, 3


def plant_tuple(pp) -> tuple:
    """The plant vector as a tuple of floats, the form :func:`simulate_kernel` is fast with.

    Every function here also accepts the array, but numba passes a tuple by value: the hot loop then
    holds no array reference that needs counting at each inlined call, which halves the time a
    step takes. The values, and so the results, are the same.
    """
    return tuple(float(v) for v in pp)


@jit(inline="always")
def muscle_pair(pp, table, theta, p_flexor, p_extensor):
    """Forces, volumes (with dead volume) and dV/dx of both sides at angle θ, absolute pressures."""
    e1, e2 = contractions(theta, pp[PP_XN], pp[PP_RADIUS], pp[PP_THETA_N], pp[PP_LTOT])
    patm = pp[PP_PATM]
    f1, v1, a1, _ = muscle_state(table, pp[PP_EPS_MIN], pp[PP_EPS_MAX], pp[PP_INV_STEP], pp[PP_KF], pp[PP_LTOT],
                                 pp[PP_NP], p_flexor - patm, e1)
    f2, v2, a2, _ = muscle_state(table, pp[PP_EPS_MIN], pp[PP_EPS_MAX], pp[PP_INV_STEP], pp[PP_KF], pp[PP_LTOT],
                                 pp[PP_NP], p_extensor - patm, e2)
    return f1, f2, v1 + pp[PP_VDEAD], v2 + pp[PP_VDEAD], a1, a2


@jit(inline="always")
def plant_step(pp, table, theta, omega, p1, p2, pv1, pv2, yield_torque, valve_in1, valve_in2, yield_cmd,
               decay_valve, dp, ds):
    """Advance the plant by one step with held inputs. Returns the new state and the torques used.

    valve_in*: absolute pressures at the valve inputs (delayed, clipped commands); yield_cmd: the
    yield torque the coil is driven towards [N m]; dp, ds: the brake driver's parameters and its
    state, advanced in place (:mod:`pamarm.models.driver`; the voltage drive's coil lag is in dp).
    """
    dt = pp[PP_DT]
    inertia = pp[PP_INERTIA]
    f1, f2, v1, v2, a1, a2 = muscle_pair(pp, table, theta, p1, p2)
    tau_muscle = pp[PP_RADIUS] * (f1 - f2)
    tau_gravity = gravity_torque(theta, pp[PP_GRAVITY_MOMENT])
    tau_damping = -pp[PP_DAMPING] * omega
    omega_free = omega + dt * (tau_muscle + tau_gravity + tau_damping) / inertia
    capacity = pp[PP_TOFF] + yield_torque
    omega_new, tau_brake = coulomb_projection(omega_free, capacity, pp[PP_CV], inertia, dt)
    # hard end stops: the projection removes the velocity that would cross a limit
    tau_stop = 0.0
    theta_new = theta + dt * omega_new
    if theta_new > pp[PP_ANGLE_MAX] and omega_new > 0.0:
        limited = max((pp[PP_ANGLE_MAX] - theta) / dt, 0.0)
        tau_stop = inertia * (limited - omega_new) / dt
        omega_new = limited
        theta_new = theta + dt * omega_new
    elif theta_new < pp[PP_ANGLE_MIN] and omega_new < 0.0:
        limited = min((pp[PP_ANGLE_MIN] - theta) / dt, 0.0)
        tau_stop = inertia * (limited - omega_new) / dt
        omega_new = limited
        theta_new = theta + dt * omega_new
    mdot1 = iso6358_mass_flow(pv1, p1, pp[PP_C], pp[PP_B], pp[PP_BETA], pp[PP_RHO0], pp[PP_T0], pp[PP_T])
    mdot2 = iso6358_mass_flow(pv2, p2, pp[PP_C], pp[PP_B], pp[PP_BETA], pp[PP_RHO0], pp[PP_T0], pp[PP_T])
    xdot = pp[PP_RADIUS] * omega_new
    p1_new = p1 + dt * chamber_pressure_rate(p1, v1, a1, xdot, mdot1, pp[PP_N], pp[PP_R], pp[PP_T])
    p2_new = p2 + dt * chamber_pressure_rate(p2, v2, a2, -xdot, mdot2, pp[PP_N], pp[PP_R], pp[PP_T])
    pv1_new = first_order_update(pv1, valve_in1, decay_valve)
    pv2_new = first_order_update(pv2, valve_in2, decay_valve)
    yield_new = driver_step(dp, ds, yield_torque, yield_cmd)
    return (theta_new, omega_new, p1_new, p2_new, pv1_new, pv2_new, yield_new,
            f1, f2, tau_muscle, tau_brake, tau_damping, tau_gravity, tau_stop)


@jit
def simulate_kernel(pp, table, map_voltage, map_yield, law, cp, cs, noise, n_periods, steps_per_period,
                    delay_periods, p_initial, p_target, out, dp, ds):
    """Run ``n_periods`` control periods; write one row per control sample (n_periods + 1 rows) into
    ``out`` (see :mod:`pamarm.sim.signals`). Returns (status, rows written, steps taken)."""
    dt = pp[PP_DT]
    period = pp[PP_PERIOD]
    patm = pp[PP_PATM]
    pmax = pp[PP_PMAX]
    gm = pp[PP_GRAVITY_MOMENT]
    inertia = pp[PP_INERTIA]
    decay_valve = math.exp(-dt / pp[PP_TAU_V])
    vel_mode = int(pp[PP_VEL_MODE])

    theta = pp[PP_THETA0]
    omega = 0.0
    p1 = patm + p_initial[0]
    p2 = patm + p_initial[1]
    pv1, pv2 = p1, p2
    yield_torque = 0.0
    ring = np.empty((delay_periods + 1, 2))
    for i in range(delay_periods + 1):
        ring[i, 0] = p_initial[0]
        ring[i, 1] = p_initial[1]
    frame = np.zeros(FRAME_SIZE)
    law_out = np.zeros(OUT_SIZE)
    previous_angle = math.nan
    work_muscle = work_brake = work_damping = work_stop = 0.0
    energy0 = potential_energy(theta, gm)
    status = STATUS_OK
    steps = 0
    rows = 0
    slot = 0
    for k in range(n_periods + 1):
        if not (math.isfinite(theta) and math.isfinite(omega) and math.isfinite(p1) and math.isfinite(p2)
                and math.isfinite(pv1) and math.isfinite(pv2) and math.isfinite(yield_torque)):
            status = STATUS_NONFINITE
            break
        if p1 <= 0.0 or p2 <= 0.0:
            status = STATUS_PRESSURE
            break
        if theta < pp[PP_ANGLE_MIN] - 1e-9 or theta > pp[PP_ANGLE_MAX] + 1e-9:
            status = STATUS_ANGLE
            break
        # --- control sample: sensors, controller, held outputs ---
        f1, f2, _, _, _, _ = muscle_pair(pp, table, theta, p1, p2)
        previous_angle = measure(frame, theta, omega, f1, f2, p1 - patm, p2 - patm, pp[PP_RES], vel_mode,
                                 previous_angle, period, noise, k, pp[PP_ANGLE_NOISE], pp[PP_FORCE_NOISE],
                                 pp[PP_PRESSURE_NOISE])
        brake_law_step(law, cp, cs, frame, map_voltage, map_yield, law_out)
        # ring buffer: slot = k mod (L+1) holds this sample's command, late = (k − L) mod (L+1) the one
        # issued L samples ago (counters instead of integer division, which is slow)
        ring[slot, 0] = p_target[0]
        ring[slot, 1] = p_target[1]
        late = slot + 1 if slot < delay_periods else 0
        slot = late
        valve_in1 = patm + min(max(ring[late, 0], 0.0), pmax)
        valve_in2 = patm + min(max(ring[late, 1], 0.0), pmax)
        yield_cmd = interp_map(law_out[OUT_VOLTAGE], map_voltage, map_yield)
        n_sub = steps_per_period if k < n_periods else 1
        for j in range(n_sub):
            (theta_n, omega_n, p1_n, p2_n, pv1_n, pv2_n, yield_n, f1, f2, tau_m, tau_b, tau_d, tau_g,
             tau_s) = plant_step(pp, table, theta, omega, p1, p2, pv1, pv2, yield_torque, valve_in1, valve_in2,
                                 yield_cmd, decay_valve, dp, ds)
            if j == 0:
                kinetic = 0.5 * inertia * omega * omega
                potential = potential_energy(theta, gm)
                out[k, S.SIG_TIME] = k * period
                out[k, S.SIG_THETA] = theta
                out[k, S.SIG_OMEGA] = omega
                out[k, S.SIG_P_FLEXOR] = p1 - patm
                out[k, S.SIG_P_EXTENSOR] = p2 - patm
                out[k, S.SIG_PV_FLEXOR] = pv1 - patm
                out[k, S.SIG_PV_EXTENSOR] = pv2 - patm
                out[k, S.SIG_PCMD_FLEXOR] = p_target[0]
                out[k, S.SIG_PCMD_EXTENSOR] = p_target[1]
                out[k, S.SIG_F_FLEXOR] = f1
                out[k, S.SIG_F_EXTENSOR] = f2
                out[k, S.SIG_BRAKE_CMD] = law_out[OUT_VOLTAGE]
                out[k, S.SIG_BRAKE_TORQUE_CMD] = law_out[OUT_TORQUE]
                out[k, S.SIG_BRAKE_CAPACITY] = pp[PP_TOFF] + yield_torque
                out[k, S.SIG_TAU_MUSCLE] = tau_m
                out[k, S.SIG_TAU_BRAKE] = tau_b
                out[k, S.SIG_TAU_DAMPING] = tau_d
                out[k, S.SIG_TAU_GRAVITY] = tau_g
                out[k, S.SIG_TAU_STOP] = tau_s
                out[k, S.SIG_KINETIC] = kinetic
                out[k, S.SIG_POTENTIAL] = potential
                out[k, S.SIG_ELASTIC] = law_out[OUT_ELASTIC]
                out[k, S.SIG_VIBRATION] = law_out[OUT_KINETIC] + law_out[OUT_ELASTIC]
                out[k, S.SIG_WORK_MUSCLE] = work_muscle
                out[k, S.SIG_WORK_BRAKE] = work_brake
                out[k, S.SIG_WORK_DAMPING] = work_damping
                out[k, S.SIG_WORK_STOP] = work_stop
                out[k, S.SIG_RESIDUAL] = kinetic + potential - energy0 - (work_muscle + work_brake + work_damping + work_stop)
                out[k, S.SIG_BRAKE_ACTIVE] = law_out[OUT_ACTIVE]
                out[k, S.SIG_ANGLE_MEASURED] = previous_angle
                rows = k + 1
            if k == n_periods:
                break  # the last row only reports the final state
            work_muscle += tau_m * omega_n * dt
            work_brake += tau_b * omega_n * dt
            work_damping += tau_d * omega_n * dt
            # the stop changes ω impulsively from ω_pre = ω⁺ − dt τ_s/I to ω⁺: its work is the kinetic
            # energy it removes, ½I(ω⁺² − ω_pre²) = τ_s dt (ω⁺ + ω_pre)/2
            work_stop += tau_s * (omega_n - 0.5 * dt * tau_s / inertia) * dt
            theta, omega, p1, p2, pv1, pv2, yield_torque = theta_n, omega_n, p1_n, p2_n, pv1_n, pv2_n, yield_n
            steps += 1
    return status, rows, steps
