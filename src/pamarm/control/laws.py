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
LAW_IDS = {"none": LAW_NONE, "energy": LAW_ENERGY}

# controller parameter vector
(CP_TARGET, CP_SECTION, CP_DENOMINATOR, CP_REMAINING_FLOOR, CP_SPRING, CP_LOAD_MOMENT, CP_RADIUS,
 CP_INERTIA, CP_KA_FLEXOR, CP_KA_EXTENSOR, CP_K_FLOOR, CP_MAX_TORQUE, CP_OFF_TORQUE) = range(13)
CP_SIZE = 13
# controller state vector
CS_ACTIVE = 0
CS_SIZE = 1
# law output vector
OUT_VOLTAGE, OUT_TORQUE, OUT_ACTIVE, OUT_KINETIC, OUT_ELASTIC = range(5)
OUT_SIZE = 5


@jit(inline="always")
def vibration_energy(params, frame):
    """(W_k, W_e) from sensor values, paper eqs (1)-(10).

    W_k = ½ I θ̇²; F_e = F1 − F2 − F_L with F_L = τ_L(θ)/r (eq 9); W_e = F_e²/(2 K_sel),
    K_sel = Ka_i P_i of the muscle carrying F_e (eqs 7, 8, 10) or K1 + K2 (``spring`` = sum);
    K_i floored at ``stiffness_floor`` (model_spec §16.15).
    """
    theta = frame[FRAME_ANGLE]
    omega = frame[FRAME_VELOCITY]
    kinetic = 0.5 * params[CP_INERTIA] * omega * omega
    load_force = params[CP_LOAD_MOMENT] * math.sin(theta) / params[CP_RADIUS]
    fe = frame[FRAME_FORCE_FLEXOR] - frame[FRAME_FORCE_EXTENSOR] - load_force
    k1 = max(params[CP_KA_FLEXOR] * frame[FRAME_PRESSURE_FLEXOR], params[CP_K_FLOOR])
    k2 = max(params[CP_KA_EXTENSOR] * frame[FRAME_PRESSURE_EXTENSOR], params[CP_K_FLOOR])
    if params[CP_SPRING] == 1.0:
        elastic = fe * fe / (2.0 * (k1 + k2))
    elif fe > 0.0:
        elastic = fe * fe / (2.0 * k1)
    else:
        elastic = fe * fe / (2.0 * k2)
    return kinetic, elastic


@jit(inline="always")
def brake_law_step(law, params, state, frame, map_voltage, map_yield, out):
    """One control sample of brake law ``law``: fills ``out`` (voltage, commanded torque, ...).

    Energy law (eq 13): latched on at the first sample with θ ≥ θd − θα (model_spec §16.14), then
    τ_m = (W_k + W_e)/D with D = θα or max(θd − θ, δ), clipped to [0, T_max]; the yield command is
    clip(τ_m, 0, T_max − T_off) (spec §16.10), turned into a voltage by the inverse drive map.
    """
    kinetic, elastic = vibration_energy(params, frame)
    torque = 0.0
    if law == LAW_ENERGY:
        theta = frame[FRAME_ANGLE]
        if state[CS_ACTIVE] == 0.0 and theta >= params[CP_TARGET] - params[CP_SECTION]:
            state[CS_ACTIVE] = 1.0
        if state[CS_ACTIVE] != 0.0:
            if params[CP_DENOMINATOR] == 0.0:
                denominator = params[CP_SECTION]
            else:
                denominator = max(params[CP_TARGET] - theta, params[CP_REMAINING_FLOOR])
            torque = (kinetic + elastic) / denominator
            torque = min(max(torque, 0.0), params[CP_MAX_TORQUE])
    yield_cmd = min(max(torque, 0.0), params[CP_MAX_TORQUE] - params[CP_OFF_TORQUE])
    out[OUT_VOLTAGE] = voltage_for_yield_torque(yield_cmd, map_voltage, map_yield)
    out[OUT_TORQUE] = torque
    out[OUT_ACTIVE] = state[CS_ACTIVE]
    out[OUT_KINETIC] = kinetic
    out[OUT_ELASTIC] = elastic


def law_parameters(rig: Rig, area_slope_flexor: float, area_slope_extensor: float) -> np.ndarray:
    """Pack a rig's controller settings into the flat parameter vector of the laws."""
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
    p[CP_K_FLOOR] = c.stiffness_floor
    p[CP_MAX_TORQUE] = rig.brake.max_torque
    p[CP_OFF_TORQUE] = rig.brake.off_torque
    return p


class BrakeController:
    """A brake law as a stateful discrete-time object (for real-time loops and tests).

    ``step(frame)`` takes a sensor frame (see :mod:`pamarm.models.sensors`) and returns the held
    command voltage; the last outputs are in ``.output``. The simulation kernel runs the very same
    :func:`brake_law_step`.
    """

    def __init__(self, rig: Rig, area_slope_flexor: float, area_slope_extensor: float, law: str | None = None):
        self.law_name = law or rig.controller.law
        self.law = LAW_IDS[self.law_name]
        self.sample_period = rig.controller.sample_period
        self.params = law_parameters(rig, area_slope_flexor, area_slope_extensor)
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
