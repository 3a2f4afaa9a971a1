"""Brake laws as discrete-time controllers (model_spec §8, §10), and their registry entries.

Each law is one compiled function of (parameters, state, sensor frame) so that the same code runs
inside the simulation kernel, in the reference solver and in a real-time loop (through
:class:`BrakeController`). A law sees only the sensor frame: encoder angle, velocity estimate, the
two load cells and the two pressures. Parameters, state and frame are named records passed by
value (:class:`LawParams`, :class:`LawState`, :class:`~pamarm.models.sensors.Frame`).

Every law returns a torque *capacity* τ ≥ 0: the brake is passive and opposes motion by itself
(model_spec §10), so no law can add energy. :func:`brake_law_step` clips τ to [0, T_max], turns it
into the yield command clip(τ, 0, T_max − T_off) (spec §16.10) and the voltage of the inverse drive
map, and updates the nominal observer of the capacity the brake develops (used by switching laws).

The laws are registered at the bottom of this module (:mod:`pamarm.control.registry`); the
compiled dispatch runs the laws registered here through a static branch
(:func:`builtin_law_torque`) and any law registered later through a function pointer (``law_fn``).
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from pamarm._jit import NOJIT, call, jit, python_function
from pamarm.control.registry import LAWS, LAWS_BY_ID, MAX_GAINS, BrakeLaw, FreeParameter, get_law, register_law
from pamarm.models.arm import turned_to
from pamarm.models.brake import voltage_for_yield_torque
from pamarm.models.driver import nominal_time_constant
from pamarm.models.sensors import Frame
from pamarm.units import RAD_PER_DEG

if TYPE_CHECKING:  # the rig is read by attribute: control sits below the parameter sets
    from pamarm.params import Rig


class LawParams(NamedTuple):
    """What a law knows about the rig and the task (SI), and its own ``gains`` (registry)."""

    target: float  # θd [rad]
    section: float  # θα [rad]
    remaining_floor: float  # δ of the remaining-angle denominator [rad]
    spring_sum: float  # 1.0: K = K1 + K2 in W_e; 0.0: the loaded muscle's (paper)
    load_moment: float  # F_L = load_moment sinθ / r [N m]
    radius: float  # pulley radius r [m]
    inertia: float  # I of W_k [kg m²]
    area_slope_flexor: float  # n_p Ka1 at the target [m]
    area_slope_extensor: float  # n_p Ka2 at the target [m]
    resistance_slope_flexor: float  # n_p kb1 at the target [N/m] (0 for the straight-fibre muscle, eq 4)
    resistance_slope_extensor: float  # n_p kb2 at the target [N/m]
    stiffness_floor: float  # lower bound of K_i = Ka_i P_i [N/m]
    max_torque: float  # T_max [N m]
    off_torque: float  # T_off [N m]
    estimate_decay: float  # exp(−T/τ) of the capacity observer
    gains: tuple[float, float, float, float]  # the law's own numbers (BrakeLaw.gains)


class LawState(NamedTuple):
    """The law's memory between samples: the latch and the estimated brake capacity [N m]; and the
    last encoder angle [rad] with its sin and cos (NaN before the first sample), from which the
    next sample's are turned (:func:`pamarm.models.arm.turned_to`: a few multiplications, no call of
    the library at every sample; the library's for a jump beyond 0.01 rad and for the first)."""

    active: float
    capacity_estimate: float
    angle: float
    sin_angle: float
    cos_angle: float


class LawOutput(NamedTuple):
    """One sample's outputs: command voltage [V], commanded torque τm [N m], latch, W_k and W_e [J]."""

    voltage: float
    torque: float
    active: float
    kinetic_energy: float
    elastic_energy: float


INITIAL_STATE = LawState(0.0, 0.0, math.nan, 0.0, 1.0)
NO_OUTPUT = LawOutput(0.0, 0.0, 0.0, 0.0, 0.0)


@jit
def vibration_energy(p, frame):
    """(W_k, W_e) from sensor values, paper eqs (1)-(10).

    W_k = ½ I θ̇²; F_e = F1 − F2 − F_L with F_L = τ_L(θ)/r (eq 9); W_e = F_e²/(2 K_sel),
    K_sel = K_i of the muscle carrying F_e (eqs 7, 8, 10) or K1 + K2 (``spring`` = sum), with the
    muscle model's own stiffness K_i = Ka_i P_i − kb_i (for the paper's straight-fibre muscle kb_i = 0:
    eq (4), K_i = Ka_i P_i); K_i floored at ``stiffness_floor`` (model_spec §16.15).
    """
    return vibration_energy_sin(p, frame, math.sin(frame.angle))


@jit
def vibration_energy_sin(p, frame, sin_theta):
    """:func:`vibration_energy` with sin θ of the encoder angle given."""
    omega = frame.velocity
    kinetic = 0.5 * p.inertia * omega * omega
    load_force = p.load_moment * sin_theta / p.radius
    fe = frame.force_flexor - frame.force_extensor - load_force
    k1 = max(p.area_slope_flexor * frame.pressure_flexor - p.resistance_slope_flexor, p.stiffness_floor)
    k2 = max(p.area_slope_extensor * frame.pressure_extensor - p.resistance_slope_extensor, p.stiffness_floor)
    if p.spring_sum == 1.0:
        elastic = fe * fe / (2.0 * (k1 + k2))
    elif fe > 0.0:
        elastic = fe * fe / (2.0 * k1)
    else:
        elastic = fe * fe / (2.0 * k2)
    return kinetic, elastic


@jit
def latched(p, s, theta):
    """1.0 once θ ≥ θd − θα has been reached (the latch of model_spec §16.14), else 0.0."""
    if s.active == 0.0 and theta >= p.target - p.section:
        return 1.0
    return s.active


# --- the laws (gains in brackets: their order in LawParams.gains) -------------------------------


@jit
def no_brake(p, s, frame, kinetic, elastic):
    """Passive off: the brake fitted and off (T_off only)."""
    return 0.0, s.active


@jit
def energy_law(p, s, frame, kinetic, elastic):
    """The paper's law (eq 13): once latched, τ = (W_k + W_e)/D with D = θα, or the remaining
    angle max(θd − θ, δ) [gains: remaining-denominator flag]."""
    active = latched(p, s, frame.angle)
    torque = 0.0
    if active != 0.0:
        if p.gains[0] == 0.0:
            denominator = p.section
        else:
            denominator = max(p.target - frame.angle, p.remaining_floor)
        torque = (kinetic + elastic) / denominator
    return torque, active


@jit
def remaining_law(p, s, frame, kinetic, elastic):
    """The energy law with the remaining-angle denominator D = max(θd − θ, δ)."""
    active = latched(p, s, frame.angle)
    torque = 0.0
    if active != 0.0:
        torque = (kinetic + elastic) / max(p.target - frame.angle, p.remaining_floor)
    return torque, active


@jit
def constant_law(p, s, frame, kinetic, elastic):
    """Passive on: τ = T_c always, or once latched [gains: T_c, section-window flag]."""
    if p.gains[1] == 0.0:
        return p.gains[0], 1.0
    active = latched(p, s, frame.angle)
    return (p.gains[0] if active != 0.0 else 0.0), active


@jit
def onoff_law(p, s, frame, kinetic, elastic):
    """Simple on/off: τ = T_max once latched."""
    active = latched(p, s, frame.angle)
    return (p.max_torque if active != 0.0 else 0.0), active


@jit
def skyhook_law(p, s, frame, kinetic, elastic):
    """Skyhook / variable viscous: τ = c_sky |θ̇| [gains: c_sky]."""
    return p.gains[0] * abs(frame.velocity), 1.0


@jit
def bangbang_law(p, s, frame, kinetic, elastic):
    """Bang-bang (Lyapunov): τ = T_bb while θ̇ (θ − θd) > 0, else 0 [gains: T_bb]."""
    on = frame.velocity * (frame.angle - p.target) > 0.0
    return (p.gains[0] if on else 0.0), (1.0 if on else 0.0)


@jit
def clipped_law(p, s, frame, kinetic, elastic):
    """Clipped-optimal: u_d = −k_p e − k_d θ̇ (e = θ − θd), on only when u_d θ̇ < 0 (dissipative),
    continuous (τ = |u_d|) or switching (τ = T_max while |u_d| exceeds the estimated capacity)
    [gains: k_p, k_d, switching flag]."""
    desired = -p.gains[0] * (frame.angle - p.target) - p.gains[1] * frame.velocity
    dissipative = desired * frame.velocity < 0.0
    torque = 0.0
    if p.gains[2] == 0.0:
        torque = abs(desired) if dissipative else 0.0
    elif dissipative and abs(desired) > s.capacity_estimate:
        torque = p.max_torque
    return torque, (1.0 if torque > 0.0 else 0.0)


@jit
def gaussian_law(p, s, frame, kinetic, elastic):
    """Position-shaped: τ = T_g exp(−e²/(2σ²)) once latched [gains: σ, T_g]."""
    active = latched(p, s, frame.angle)
    torque = 0.0
    if active != 0.0:
        e = frame.angle - p.target
        sigma = p.gains[0]
        torque = p.gains[1] * math.exp(-0.5 * e * e / (sigma * sigma))
    return torque, active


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


def law_inertia(rig: Rig) -> float:
    """The inertia the laws assume: ``controller.inertia``, or the plant's when it is 0."""
    return rig.controller.inertia if rig.controller.inertia > 0.0 else rig.inertia


def _clipped_gains(rig: Rig) -> tuple[float, float, float]:
    c, t = rig.controller, rig.task
    # the linearised joint about theta_d: the muscles' stiffness S_d plus gravity's, (M2 g l'G + m_L g l) cos(theta_d)
    joint_stiffness = t.stiffness + rig.gravity_moment * math.cos(t.target)
    kp, kd = lqr_gains(joint_stiffness, rig.arm.joint_damping, law_inertia(rig), c.lqr_angle_weight, c.lqr_speed_weight)
    return kp, kd, 0.0 if c.clipped_mode == "continuous" else 1.0


# --- registry entries ----------------------------------------------------------------------------

_SECTION = FreeParameter("dissipation_section", "theta_alpha", "deg", 1 / RAD_PER_DEG, 2 * RAD_PER_DEG, 60 * RAD_PER_DEG,
                         tuple(d * RAD_PER_DEG for d in (2, 5, 10, 15, 20, 25, 30, 40, 50)))

register_law(BrakeLaw("none", no_brake, "passive off: the brake fitted and off (T_off only)"))
register_law(BrakeLaw(
    "energy", energy_law, "the paper's energy law, tau = (W_k + W_e)/theta_alpha inside the section",
    pack=lambda rig: (0.0 if rig.controller.denominator == "section" else 1.0,), free=(_SECTION,), section=True))
register_law(BrakeLaw(
    "constant", constant_law, "passive on: a constant torque, always or inside the section",
    pack=lambda rig: (rig.controller.constant_torque, 0.0 if rig.controller.constant_window == "always" else 1.0),
    free=(FreeParameter("constant_torque", "T_c", "N m", 1.0, 0.05, 5.6, (0.25, 0.5, 1.0, 2.0, 3.0, 4.0)),),
    section=lambda rig: rig.controller.constant_window == "section"))
register_law(BrakeLaw("onoff", onoff_law, "simple on/off: T_max inside the section (the group's earlier method)",
                      free=(_SECTION,), section=True))
register_law(BrakeLaw(
    "skyhook", skyhook_law, "skyhook / variable viscous: tau = min(T_max, c_sky |omega|)", gains=("skyhook_damping",),
    free=(FreeParameter("skyhook_damping", "c_sky", "N m s/rad", 1.0, 0.05, 20.0, (0.1, 0.2, 0.4, 0.88, 1.5, 3.0, 6.0),
                        log=True),)))
register_law(BrakeLaw(
    "bangbang", bangbang_law, "bang-bang (Lyapunov): T_bb while moving away from the target, else 0",
    gains=("bangbang_torque",),
    free=(FreeParameter("bangbang_torque", "T_bb", "N m", 1.0, 0.1, 5.6, (0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 5.6)),)))
register_law(BrakeLaw(
    "clipped", clipped_law, "clipped-optimal: the LQR torque of the linearised joint, only when it is dissipative",
    pack=_clipped_gains,
    free=(FreeParameter("lqr_angle_weight", "q_theta", "N^2 m^2/rad^2", 1.0, 0.1, 1e7,
                        (1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6), log=True),
          FreeParameter("lqr_speed_weight", "q_omega", "N^2 m^2 s^2/rad^2", 1.0, 0.0, 100.0, (0.0, 1.0, 3.0, 10.0, 30.0)))))
register_law(BrakeLaw(
    "gaussian", gaussian_law, "position-shaped: T_g exp(-e^2/(2 sigma^2)) inside the section",
    gains=("gaussian_width", "gaussian_torque"),
    free=(FreeParameter("gaussian_width", "sigma", "deg", 1 / RAD_PER_DEG, 0.5 * RAD_PER_DEG, 30 * RAD_PER_DEG,
                        tuple(d * RAD_PER_DEG for d in (0.5, 1, 2, 5, 10, 20)), log=True),
          FreeParameter("gaussian_torque", "T_g", "N m", 1.0, 0.1, 5.6, (0.5, 1.0, 2.0, 4.0, 5.6))),
    section=True))  # it latches on inside the section
register_law(BrakeLaw("remaining", remaining_law,
                      "the energy law with the remaining-angle denominator D = max(theta_d - theta, delta)",
                      free=(_SECTION,), section=True))

#: The step functions of the laws registered above, in id order: the compiled dispatch branches on
#: them statically (a law registered later is called through ``law_fn``).
BUILTIN_STEPS = tuple(law.step for law in LAWS.values())
N_BUILTIN = len(BUILTIN_STEPS)


def builtin_law_torque(law_id, p, s, frame, kinetic, elastic):
    """(τ, latch) of law ``law_id``, one of the laws registered in this module. Compiled, it is an
    if/elif chain over :data:`BUILTIN_STEPS`, written out from the registry
    (:func:`_compiled_builtin_law_torque`); in plain Python it calls the registered step."""
    return LAWS_BY_ID[law_id].step(p, s, frame, kinetic, elastic)


if not NOJIT:
    from numba.extending import overload

    @overload(builtin_law_torque, jit_options={"forceinline": True})
    def _compiled_builtin_law_torque(law_id, p, s, frame, kinetic, elastic):
        """The static dispatch, as fast as a hand-written one (a loop over the laws with
        ``literal_unroll`` costs three times the law)."""
        lines = ["def dispatch(law_id, p, s, frame, kinetic, elastic):"]
        for i in range(N_BUILTIN):
            lines.append(f"    {'if' if i == 0 else 'elif'} law_id == {i}:")
            lines.append(f"        return step_{i}(p, s, frame, kinetic, elastic)")
        lines.append("    return 0.0, s.active")
        scope = {f"step_{i}": step for i, step in enumerate(BUILTIN_STEPS)}
        exec("\n".join(lines), scope)
        return scope["dispatch"]


@jit
def brake_law_command(law_id, law_fn, p, s, frame):
    """:func:`brake_law_step` up to the drive map: (yield command [N m], the :class:`LawOutput`
    with its voltage still 0, new :class:`LawState`).

    It takes no array: a compiled function that holds an array across the call to ``law_fn``
    (opaque to LLVM) keeps numba's reference count on the array around it, an atomic increment
    and decrement of each of the drive map's two arrays at every control sample, which the kernel
    (it inlines this function and calls :func:`with_voltage` itself) no longer pays."""
    sin_angle, cos_angle = turned_to(s.sin_angle, s.cos_angle, s.angle, frame.angle)
    kinetic, elastic = vibration_energy_sin(p, frame, sin_angle)
    if law_id < N_BUILTIN:
        torque, active = builtin_law_torque(law_id, p, s, frame, kinetic, elastic)
    else:  # a law registered elsewhere: through its compiled function pointer (plain Python: its step)
        torque, active = law_fn(p, s, frame, kinetic, elastic)
    torque = min(max(torque, 0.0), p.max_torque)
    yield_cmd = min(max(torque, 0.0), p.max_torque - p.off_torque)
    # nominal first-order observer of the capacity the brake develops (used by switching laws)
    estimate = p.off_torque + yield_cmd + p.estimate_decay * (s.capacity_estimate - p.off_torque - yield_cmd)
    return yield_cmd, LawOutput(0.0, torque, active, kinetic, elastic), LawState(active, estimate, frame.angle, sin_angle, cos_angle)


@jit
def with_voltage(yield_cmd, out, map_voltage, map_yield):
    """``out`` with the voltage that the inverse drive map gives ``yield_cmd``."""
    return LawOutput(voltage_for_yield_torque(yield_cmd, map_voltage, map_yield), out.torque, out.active,
                     out.kinetic_energy, out.elastic_energy)


@jit(entry=True)
def brake_law_step(law_id, law_fn, p, s, frame, map_voltage, map_yield):
    """One control sample of brake law ``law_id``: (:class:`LawOutput`, new :class:`LawState`).
    ``law_fn``: :func:`law_function` of the law (called only for a law registered elsewhere than
    in this module).

    τ is clipped to [0, T_max]; the yield command is clip(τ, 0, T_max − T_off) (spec §16.10),
    turned into a voltage by the inverse drive map; the capacity observer follows the yield command
    through the drive's nominal first-order lag.
    """
    yield_cmd, out, state = brake_law_command(law_id, law_fn, p, s, frame)
    return with_voltage(yield_cmd, out, map_voltage, map_yield), state


def law_parameters(rig: Rig, area_slope_flexor: float, area_slope_extensor: float, law: str | None = None,
                   resistance_slope_flexor: float = 0.0, resistance_slope_extensor: float = 0.0) -> LawParams:
    """The :class:`LawParams` of ``law`` (default: the rig's) on ``rig``; ``area_slope_*`` and
    ``resistance_slope_*``: Ka and kb of one muscle of each side at the target (from the pressure
    controller).

    The muscles' spring K_i = Ka_i P_i − kb_i of eqs (3)-(10) is the muscle model's own stiffness at
    the target's contractions, except for the paper's straight-fibre muscle, whose eq (4) is
    K_i = Ka_i P_i (its rubber term kb is a few per cent of K, spec §3.3): there the kb are ignored.
    """
    c, t = rig.controller, rig.task
    entry = get_law(law or c.law)
    if c.load_model == "full":
        load_moment = rig.gravity_moment
    else:
        load_moment = c.paper_load_mass * rig.arm.gravity * rig.arm.link_length
    straight_fibre = rig.muscle.model == "straight_fibre"
    kb_flexor = 0.0 if straight_fibre else resistance_slope_flexor * rig.muscle.muscles_per_side
    kb_extensor = 0.0 if straight_fibre else resistance_slope_extensor * rig.muscle.muscles_per_side
    return LawParams(
        target=t.target,
        section=c.dissipation_section,
        remaining_floor=c.remaining_floor,
        spring_sum=0.0 if c.spring == "loaded" else 1.0,
        load_moment=load_moment,
        radius=rig.arm.pulley_radius,
        inertia=law_inertia(rig),
        area_slope_flexor=area_slope_flexor * rig.muscle.muscles_per_side,
        area_slope_extensor=area_slope_extensor * rig.muscle.muscles_per_side,
        resistance_slope_flexor=kb_flexor,
        resistance_slope_extensor=kb_extensor,
        stiffness_floor=c.stiffness_floor,
        max_torque=rig.brake.max_torque,
        off_torque=rig.brake.off_torque,
        estimate_decay=math.exp(-c.sample_period / nominal_time_constant(rig.brake)),
        gains=entry.packed_gains(rig),
    )


#: A LawParams of zeros: its numba type is that of every law's parameters.
_ZERO_PARAMS = LawParams(*([0.0] * (len(LawParams._fields) - 1)), (0.0,) * MAX_GAINS)


@functools.lru_cache(maxsize=None)
def _compiled_law(law: BrakeLaw):
    import numba
    from numba import types

    signature = types.UniTuple(types.float64, 2)(numba.typeof(_ZERO_PARAMS), numba.typeof(INITIAL_STATE),
                                                 numba.typeof(Frame(*([0.0] * len(Frame._fields)))), types.float64,
                                                 types.float64)
    return numba.cfunc(signature, cache=True)(python_function(law.step))


def law_function(name: str):
    """The ``law_fn`` argument of :func:`brake_law_step` for law ``name``: its step compiled as a
    function pointer (cached on disk); for a law of this module (statically dispatched) that of
    ``none``, which is never called. Plain Python with ``PAMARM_NOJIT=1``."""
    law = get_law(name)
    if law.law_id < N_BUILTIN:
        law = LAWS["none"]
    if NOJIT:
        return law.step
    return _compiled_law(law)


def yield_map_arrays(brake) -> tuple[np.ndarray, np.ndarray]:
    """The drive map (voltage, yield torque above T_off) as arrays for the compiled code."""
    mv, my = brake.yield_map()
    return np.asarray(mv, dtype=float), np.asarray(my, dtype=float)


class BrakeController:
    """A brake law as a stateful discrete-time object (for real-time loops and tests).

    ``step(frame)`` takes a sensor frame (a :class:`~pamarm.models.sensors.Frame`, or the six
    values in its order) and returns the held command voltage; the last outputs are in
    ``.output`` (a :class:`LawOutput`). The simulation kernel runs the very same
    :func:`brake_law_step`.
    """

    def __init__(self, rig: Rig, area_slope_flexor: float, area_slope_extensor: float, law: str | None = None,
                 resistance_slope_flexor: float = 0.0, resistance_slope_extensor: float = 0.0):
        self.law_name = law or rig.controller.law
        self.law = get_law(self.law_name).law_id
        self.sample_period = rig.controller.sample_period
        self.params = law_parameters(rig, area_slope_flexor, area_slope_extensor, self.law_name,
                                     resistance_slope_flexor, resistance_slope_extensor)
        self.map_voltage, self.map_yield = yield_map_arrays(rig.brake)
        self._law_fn = law_function(self.law_name)
        self.state = INITIAL_STATE
        self.output = NO_OUTPUT

    def reset(self) -> None:
        self.state = INITIAL_STATE
        self.output = NO_OUTPUT

    def step(self, frame) -> float:
        f = frame if isinstance(frame, Frame) else Frame(*(float(v) for v in frame))
        self.output, self.state = call(brake_law_step, self.law, self._law_fn, self.params, self.state, f,
                                       self.map_voltage, self.map_yield)
        return float(self.output.voltage)
