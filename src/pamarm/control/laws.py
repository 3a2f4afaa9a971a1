"""Brake laws as discrete-time controllers (model_spec §8, §10).

Each law is one compiled function of (parameters, state, sensor frame) so that the same code runs
inside the simulation kernel and in a real-time loop (through :class:`BrakeController`). A law sees
only the sensor frame: encoder angle, velocity estimate, the two load cells and the two pressures.
"""

from __future__ import annotations

import math

import numpy as np

from pamarm._jit import jit
from pamarm.models.brake import voltage_for_yield_torque
from pamarm.models.sensors import (
    FRAME_ANGLE,
    FRAME_FORCE_EXTENSOR,
    FRAME_FORCE_FLEXOR,
    FRAME_PRESSURE_EXTENSOR,
    FRAME_PRESSURE_FLEXOR,
    FRAME_VELOCITY,
)
from pamarm.params import Rig

LAW_NONE, LAW_ENERGY = 0, 1
# baseline semi-active laws (model_spec §10)
LAW_CONSTANT, LAW_ONOFF, LAW_SKYHOOK, LAW_BANGBANG, LAW_CLIPPED, LAW_GAUSSIAN, LAW_REMAINING = 2, 3, 4, 5, 6, 7, 8
LAW_IDS = {
    "none": LAW_NONE,
    "energy": LAW_ENERGY,
    "constant": LAW_CONSTANT,
    "onoff": LAW_ONOFF,
    "skyhook": LAW_SKYHOOK,
    "bangbang": LAW_BANGBANG,
    "clipped": LAW_CLIPPED,
    "gaussian": LAW_GAUSSIAN,
    "remaining": LAW_REMAINING,
}
#: One line per law, for help texts and reports.
LAW_DESCRIPTIONS = {
    "none": "passive off: the brake fitted and off (T_off only)",
    "energy": "the paper's energy law, tau = (W_k + W_e)/theta_alpha inside the section",
    "constant": "passive on: a constant torque, always or inside the section",
    "onoff": "simple on/off: T_max inside the section (the group's earlier method)",
    "skyhook": "skyhook / variable viscous: tau = min(T_max, c_sky |omega|)",
    "bangbang": "bang-bang (Lyapunov): T_bb while moving away from the target, else 0",
    "clipped": "clipped-optimal: the LQR torque of the linearised joint, only when it is dissipative",
    "gaussian": "position-shaped: T_g exp(-e^2/(2 sigma^2)) inside the section",
    "remaining": "the energy law with the remaining-angle denominator D = max(theta_d - theta, delta)",
}

# controller parameter vector (the first 13 entries are the energy law's; the muscles' kb at the end)
(CP_TARGET, CP_SECTION, CP_DENOMINATOR, CP_REMAINING_FLOOR, CP_SPRING, CP_LOAD_MOMENT, CP_RADIUS,
 CP_INERTIA, CP_KA_FLEXOR, CP_KA_EXTENSOR, CP_K_FLOOR, CP_MAX_TORQUE, CP_OFF_TORQUE,
 CP_CONSTANT_TORQUE, CP_CONSTANT_WINDOW, CP_SKYHOOK, CP_BANGBANG_TORQUE, CP_LQR_KP, CP_LQR_KD, CP_CLIPPED_MODE,
 CP_ESTIMATE_DECAY, CP_GAUSS_WIDTH, CP_GAUSS_TORQUE, CP_KB_FLEXOR, CP_KB_EXTENSOR) = range(25)
CP_SIZE = 25
# controller state vector: latch, estimated brake capacity (observer of the drive lag)
CS_ACTIVE, CS_TORQUE_ESTIMATE = 0, 1
CS_SIZE = 2
# law output vector
OUT_VOLTAGE, OUT_TORQUE, OUT_ACTIVE, OUT_KINETIC, OUT_ELASTIC = range(5)
OUT_SIZE = 5


@jit(inline="always")
def vibration_energy(params, frame):
    """(W_k, W_e) from sensor values, paper eqs (1)-(10).

    W_k = ½ I θ̇²; F_e = F1 − F2 − F_L with F_L = τ_L(θ)/r (eq 9); W_e = F_e²/(2 K_sel),
    K_sel = K_i of the muscle carrying F_e (eqs 7, 8, 10) or K1 + K2 (``spring`` = sum), with the
    muscle model's own stiffness K_i = Ka_i P_i − kb_i (for the paper's straight-fibre muscle kb_i = 0:
    eq (4), K_i = Ka_i P_i); K_i floored at ``stiffness_floor`` (model_spec §16.15).
    """
    theta = frame[FRAME_ANGLE]
    omega = frame[FRAME_VELOCITY]
    kinetic = 0.5 * params[CP_INERTIA] * omega * omega
    load_force = params[CP_LOAD_MOMENT] * math.sin(theta) / params[CP_RADIUS]
    fe = frame[FRAME_FORCE_FLEXOR] - frame[FRAME_FORCE_EXTENSOR] - load_force
    k1 = max(params[CP_KA_FLEXOR] * frame[FRAME_PRESSURE_FLEXOR] - params[CP_KB_FLEXOR], params[CP_K_FLOOR])
    k2 = max(params[CP_KA_EXTENSOR] * frame[FRAME_PRESSURE_EXTENSOR] - params[CP_KB_EXTENSOR], params[CP_K_FLOOR])
    if params[CP_SPRING] == 1.0:
        elastic = fe * fe / (2.0 * (k1 + k2))
    elif fe > 0.0:
        elastic = fe * fe / (2.0 * k1)
    else:
        elastic = fe * fe / (2.0 * k2)
    return kinetic, elastic


@jit
def _latch(params, state, theta):
    """Latch the section once θ ≥ θd − θα (model_spec §16.14); returns whether it is on."""
    if state[CS_ACTIVE] == 0.0 and theta >= params[CP_TARGET] - params[CP_SECTION]:
        state[CS_ACTIVE] = 1.0
    return state[CS_ACTIVE] != 0.0


@jit
def lqr_torque(params, frame):
    """Desired joint torque u_d = −k_p e − k_d θ̇ of the LQR on the linearised joint (e = θ − θd)."""
    e = frame[FRAME_ANGLE] - params[CP_TARGET]
    return -params[CP_LQR_KP] * e - params[CP_LQR_KD] * frame[FRAME_VELOCITY]


@jit
def brake_law_step(law, params, state, frame, map_voltage, map_yield, out):
    """One control sample of brake law ``law``: fills ``out`` (voltage, commanded torque, ...).

    Every law returns a torque *capacity* τ ≥ 0: the brake is passive and opposes motion by itself
    (model_spec §10), so no law can add energy. All see the same sensor frame and the same limits.

    energy (eq 13): latched on at the first sample with θ ≥ θd − θα (spec §16.14), then
    τ = (W_k + W_e)/D with D = θα or max(θd − θ, δ); remaining: the same with D = max(θd − θ, δ);
    constant: τ = T_c (always, or once latched); onoff: τ = T_max once latched; skyhook:
    τ = c_sky |θ̇|; bangbang: τ = T_bb while θ̇ (θ − θd) > 0; clipped: u_d = −k_p e − k_d θ̇, on only
    when u_d θ̇ < 0 (dissipative), continuous (τ = |u_d|) or switching (τ = T_max while |u_d| exceeds
    the estimated capacity); gaussian: τ = T_g exp(−e²/2σ²) once latched. τ is clipped to
    [0, T_max]; the yield command is clip(τ, 0, T_max − T_off) (spec §16.10), turned into a voltage
    by the inverse drive map.
    """
    kinetic, elastic = vibration_energy(params, frame)
    theta = frame[FRAME_ANGLE]
    omega = frame[FRAME_VELOCITY]
    tmax = params[CP_MAX_TORQUE]
    torque = 0.0
    if law == LAW_ENERGY or law == LAW_REMAINING:
        if _latch(params, state, theta):
            if law == LAW_ENERGY and params[CP_DENOMINATOR] == 0.0:
                denominator = params[CP_SECTION]
            else:
                denominator = max(params[CP_TARGET] - theta, params[CP_REMAINING_FLOOR])
            torque = (kinetic + elastic) / denominator
    elif law == LAW_CONSTANT:
        if params[CP_CONSTANT_WINDOW] == 0.0:
            state[CS_ACTIVE] = 1.0
            torque = params[CP_CONSTANT_TORQUE]
        elif _latch(params, state, theta):
            torque = params[CP_CONSTANT_TORQUE]
    elif law == LAW_ONOFF:
        if _latch(params, state, theta):
            torque = tmax
    elif law == LAW_SKYHOOK:
        state[CS_ACTIVE] = 1.0
        torque = params[CP_SKYHOOK] * abs(omega)
    elif law == LAW_BANGBANG:
        on = omega * (theta - params[CP_TARGET]) > 0.0
        state[CS_ACTIVE] = 1.0 if on else 0.0
        torque = params[CP_BANGBANG_TORQUE] if on else 0.0
    elif law == LAW_CLIPPED:
        desired = lqr_torque(params, frame)
        dissipative = desired * omega < 0.0
        if params[CP_CLIPPED_MODE] == 0.0:
            torque = abs(desired) if dissipative else 0.0
        elif dissipative and abs(desired) > state[CS_TORQUE_ESTIMATE]:
            torque = tmax
        state[CS_ACTIVE] = 1.0 if torque > 0.0 else 0.0
    elif law == LAW_GAUSSIAN:
        if _latch(params, state, theta):
            e = theta - params[CP_TARGET]
            sigma = params[CP_GAUSS_WIDTH]
            torque = params[CP_GAUSS_TORQUE] * math.exp(-0.5 * e * e / (sigma * sigma))
    torque = min(max(torque, 0.0), tmax)
    yield_cmd = min(max(torque, 0.0), tmax - params[CP_OFF_TORQUE])
    # nominal first-order observer of the capacity the brake develops (used by switching laws)
    decay = params[CP_ESTIMATE_DECAY]
    state[CS_TORQUE_ESTIMATE] = params[CP_OFF_TORQUE] + yield_cmd + decay * (
        state[CS_TORQUE_ESTIMATE] - params[CP_OFF_TORQUE] - yield_cmd)
    out[OUT_VOLTAGE] = voltage_for_yield_torque(yield_cmd, map_voltage, map_yield)
    out[OUT_TORQUE] = torque
    out[OUT_ACTIVE] = state[CS_ACTIVE]
    out[OUT_KINETIC] = kinetic
    out[OUT_ELASTIC] = elastic


def lqr_gains(stiffness: float, damping: float, inertia: float, angle_weight: float, speed_weight: float) -> tuple[float, float]:
    """(k_p, k_d) of the LQR on the linearised joint I ë = −S e − c ė + u.

    Cost ∫ (q_θ e² + q_ω ė² + u²) dt (u in N m). For this two-state plant the algebraic Riccati
    equation has the closed-form solution k_p = sqrt(S² + q_θ) − S and
    k_d = sqrt(c² + 2 I k_p + q_ω) − c (the tests check it against scipy's Riccati solver); it is
    evaluated once per run, so a sweep does not pay for a general solver.
    """
    kp = math.sqrt(stiffness * stiffness + angle_weight) - stiffness
    kd = math.sqrt(damping * damping + 2.0 * inertia * kp + speed_weight) - damping
    return kp, kd


def law_parameters(rig: Rig, area_slope_flexor: float, area_slope_extensor: float,
                   resistance_slope_flexor: float = 0.0, resistance_slope_extensor: float = 0.0) -> np.ndarray:
    """Pack a rig's controller settings into the flat parameter vector of the laws.

    The muscles' spring K_i = Ka_i P_i − kb_i of eqs (3)-(10) is the muscle model's own stiffness at
    the target's contractions, except for the paper's straight-fibre muscle, whose eq (4) is
    K_i = Ka_i P_i (its rubber term kb is a few per cent of K, spec §3.3): there the kb are ignored.
    """
    c, t = rig.controller, rig.task
    p = np.zeros(CP_SIZE)
    p[CP_TARGET] = t.target
    p[CP_SECTION] = c.dissipation_section
    p[CP_DENOMINATOR] = 0.0 if c.denominator == "section" else 1.0
    p[CP_REMAINING_FLOOR] = c.remaining_floor
    p[CP_SPRING] = 0.0 if c.spring == "loaded" else 1.0
    if c.load_model == "full":
        p[CP_LOAD_MOMENT] = rig.gravity_moment
    else:
        p[CP_LOAD_MOMENT] = c.paper_load_mass * rig.arm.gravity * rig.arm.link_length
    p[CP_RADIUS] = rig.arm.pulley_radius
    p[CP_INERTIA] = c.inertia if c.inertia > 0.0 else rig.inertia
    p[CP_KA_FLEXOR] = area_slope_flexor * rig.muscle.muscles_per_side
    p[CP_KA_EXTENSOR] = area_slope_extensor * rig.muscle.muscles_per_side
    if rig.muscle.model != "straight_fibre":
        p[CP_KB_FLEXOR] = resistance_slope_flexor * rig.muscle.muscles_per_side
        p[CP_KB_EXTENSOR] = resistance_slope_extensor * rig.muscle.muscles_per_side
    p[CP_K_FLOOR] = c.stiffness_floor
    p[CP_MAX_TORQUE] = rig.brake.max_torque
    p[CP_OFF_TORQUE] = rig.brake.off_torque
    p[CP_CONSTANT_TORQUE] = c.constant_torque
    p[CP_CONSTANT_WINDOW] = 0.0 if c.constant_window == "always" else 1.0
    p[CP_SKYHOOK] = c.skyhook_damping
    p[CP_BANGBANG_TORQUE] = c.bangbang_torque
    # the linearised joint about theta_d: the muscles' stiffness S_d plus gravity's, (M2 g l'G + m_L g l) cos(theta_d)
    joint_stiffness = t.stiffness + rig.gravity_moment * math.cos(t.target)
    kp, kd = lqr_gains(joint_stiffness, rig.arm.joint_damping, p[CP_INERTIA], c.lqr_angle_weight, c.lqr_speed_weight)
    p[CP_LQR_KP] = kp
    p[CP_LQR_KD] = kd
    p[CP_CLIPPED_MODE] = 0.0 if c.clipped_mode == "continuous" else 1.0
    from pamarm.models.driver import nominal_time_constant

    p[CP_ESTIMATE_DECAY] = math.exp(-c.sample_period / nominal_time_constant(rig.brake))
    p[CP_GAUSS_WIDTH] = c.gaussian_width
    p[CP_GAUSS_TORQUE] = c.gaussian_torque
    return p


class BrakeController:
    """A brake law as a stateful discrete-time object (for real-time loops and tests).

    ``step(frame)`` takes a sensor frame (see :mod:`pamarm.models.sensors`) and returns the held
    command voltage; the last outputs are in ``.output``. The simulation kernel runs the very same
    :func:`brake_law_step`.
    """

    def __init__(self, rig: Rig, area_slope_flexor: float, area_slope_extensor: float, law: str | None = None,
                 resistance_slope_flexor: float = 0.0, resistance_slope_extensor: float = 0.0):
        self.law_name = law or rig.controller.law
        self.law = LAW_IDS[self.law_name]
        self.sample_period = rig.controller.sample_period
        self.params = law_parameters(rig, area_slope_flexor, area_slope_extensor, resistance_slope_flexor,
                                     resistance_slope_extensor)
        mv, my = rig.brake.yield_map()
        self.map_voltage = np.asarray(mv, dtype=float)
        self.map_yield = np.asarray(my, dtype=float)
        self.state = np.zeros(CS_SIZE)
        self.output = np.zeros(OUT_SIZE)

    def reset(self) -> None:
        self.state[:] = 0.0
        self.output[:] = 0.0

    def step(self, frame) -> float:
        brake_law_step(self.law, self.params, self.state, np.asarray(frame, dtype=float), self.map_voltage,
                       self.map_yield, self.output)
        return float(self.output[OUT_VOLTAGE])
