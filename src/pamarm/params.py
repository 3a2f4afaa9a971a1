"""Parameter sets of a rig: frozen, keyword-only dataclasses with units, bounds and provenance.

Every field carries ``metadata`` with its SI ``unit``, its allowed closed range ``bounds`` (or the
allowed ``choices`` for a string) and a one-line ``doc``. Values are never defaulted here: they come
from a rig file (``rigs/<rig>/rig.toml``), so that a missing key is an error rather than a silent
fallback. Construction validates every field once, with a message naming the key, the value, the
unit and the allowed range.

The parameter sets sit above the models and controllers (which read them by attribute) and below
the simulation: ``controller.law`` is validated against the brake-law registry of
:mod:`pamarm.control.registry`, so a registered law is a valid choice everywhere at once.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from pamarm.control.registry import LAW_NAMES
from pamarm.errors import PamarmError, ParameterError  # noqa: F401 (re-exported: pamarm.params.PamarmError)
from pamarm.units import RAD_PER_DEG


def _p(unit: str, lo: float, hi: float, doc: str, *, integer: bool = False, open_lo: bool = False):
    return field(metadata={"unit": unit, "bounds": (lo, hi), "doc": doc, "integer": integer, "open_lo": open_lo})


def _choice(choices: tuple[str, ...], doc: str):
    return field(metadata={"unit": "", "choices": choices, "doc": doc})


def _table(unit: str, lo: float, hi: float, doc: str):
    return field(default=(), metadata={"unit": unit, "bounds": (lo, hi), "doc": doc, "table": True})


def _fmt_range(meta: dict) -> str:
    lo, hi = meta["bounds"]
    left = "(" if meta.get("open_lo") else "["
    unit = f" {meta['unit']}" if meta["unit"] else ""
    return f"{left}{lo:g}, {hi:g}]{unit}"


def _check_number(section: str, name: str, value: Any, meta: dict) -> float | int:
    key = f"{section}.{name}"
    unit = f" {meta['unit']}" if meta["unit"] else ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{key} = {value!r}: expected a number in {_fmt_range(meta)}, got {type(value).__name__}")
    if meta.get("integer"):
        if isinstance(value, float) and not value.is_integer():
            raise ParameterError(f"{key} = {value!r}: expected an integer in {_fmt_range(meta)}")
        value = int(value)
    else:
        value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"{key} = {value}{unit} is not finite; allowed range {_fmt_range(meta)}")
    lo, hi = meta["bounds"]
    if value < lo or value > hi or (meta.get("open_lo") and value <= lo):
        in_deg = ""
        if meta["unit"] == "rad":  # angles are typed in degrees on the command line
            left = "(" if meta.get("open_lo") else "["
            in_deg = f"; in degrees: {value / RAD_PER_DEG:.6g} outside {left}{lo / RAD_PER_DEG:.6g}, {hi / RAD_PER_DEG:.6g}]"
        raise ParameterError(f"{key} = {value:g}{unit} is outside the allowed range {_fmt_range(meta)}{in_deg}")
    return value


def _validate(obj) -> None:
    section = obj.SECTION
    for f in dataclasses.fields(obj):
        meta = f.metadata
        value = getattr(obj, f.name)
        key = f"{section}.{f.name}"
        if "choices" in meta:
            if value not in meta["choices"]:
                raise ParameterError(f"{key} = {value!r} is not one of {', '.join(meta['choices'])}")
        elif meta.get("table"):
            if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
                raise ParameterError(f"{key} = {value!r}: expected a list of numbers in {_fmt_range(meta)}")
            checked = tuple(_check_number(section, f"{f.name}[{i}]", v, meta) for i, v in enumerate(value))
            object.__setattr__(obj, f.name, checked)
        else:
            object.__setattr__(obj, f.name, _check_number(section, f.name, value, meta))


class _Section:
    SECTION = ""

    def __post_init__(self):
        _validate(self)
        self._check()

    def _check(self) -> None:
        """Cross-field checks of one section."""

    def to_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.metadata.get("table"):
                if len(v) == 0:
                    continue
                v = list(v)
            out[f.name] = v
        return out


@dataclass(frozen=True, kw_only=True)
class MuscleParams(_Section):
    """Straight-fibre muscle (paper Table 1, model_spec §3)."""

    SECTION = "muscle"
    segment_length: float = _p("m", 0.005, 1.0, "fibre length between cap and ring, l0", open_lo=True)
    n_segments: int = _p("", 1, 20, "segments in series (rings + 1)", integer=True)
    rest_radius: float = _p("m", 1e-3, 0.1, "rest radius r0 = d0/2")
    wall_thickness: float = _p("m", 1e-5, 0.01, "rubber thickness t")
    elastic_modulus: float = _p("Pa", 1e4, 1e8, "rubber elastic modulus E")
    rubber_law: str = _choice(("linear", "plane_strain", "neo_hookean"), "rubber strain-energy law")
    profile: str = _choice(("arc", "sine"), "assumed meridian shape of a bulging segment")
    fibre_stiffness: float = _p("N/m", 1e3, 1e9, "stiffness of the fibres below the table's contraction range, k_f")
    muscles_per_side: int = _p("", 1, 10, "muscles in parallel on each side, n_p (sharing one valve)", integer=True)
    eps_min: float = _p("", 1e-6, 0.05, "lowest tabulated contraction ratio")
    eps_max: float = _p("", 0.1, 0.95, "highest tabulated contraction ratio (clamp)")
    table_points: int = _p("", 50, 100000, "points of the uniform contraction table", integer=True)

    def _check(self):
        if self.eps_min >= self.eps_max:
            raise ParameterError(f"muscle.eps_min = {self.eps_min:g} must be below muscle.eps_max = {self.eps_max:g}")
        if self.profile == "arc" and self.eps_max >= 1.0 - 2.0 / math.pi:
            raise ParameterError(
                f"muscle.eps_max = {self.eps_max:g} is outside the allowed range for profile 'arc': "
                f"below 1 - 2/pi = {1 - 2 / math.pi:.4f}"
            )

    @property
    def total_length(self) -> float:
        return self.n_segments * self.segment_length


@dataclass(frozen=True, kw_only=True)
class ArmParams(_Section):
    """Link, load, pulley and joint (paper Table 2, model_spec §2 and §6)."""

    SECTION = "arm"
    link_mass: float = _p("kg", 0.0, 100.0, "mass of the 2nd link, M2")
    link_length: float = _p("m", 0.01, 5.0, "length of the 2nd link, l (the load hangs at its tip)")
    link_com: float = _p("m", 0.0, 5.0, "joint-to-centre-of-gravity distance of the link, l'G")
    link_inertia_com: float = _p("kg m^2", 0.0, 100.0, "link inertia about its centre of gravity, I_G (paper's I1)")
    pulley_radius: float = _p("m", 1e-3, 0.5, "belt pulley radius r")
    neutral_contraction: float = _p("", 0.0, 0.35, "contraction ratio of both muscles at the neutral angle, x_n / l_tot")
    neutral_angle: float = _p("rad", -math.pi, math.pi, "angle theta_n at which both muscles have the neutral contraction")
    joint_damping: float = _p("N m s/rad", 0.0, 100.0, "viscous joint and rubber damping c_j")
    gravity: float = _p("m/s^2", 0.0, 30.0, "gravitational acceleration g")
    angle_min: float = _p("rad", -math.pi, math.pi, "lower end stop of the movable range")
    angle_max: float = _p("rad", -math.pi, math.pi, "upper end stop of the movable range")

    def _check(self):
        if self.angle_min >= self.angle_max:
            raise ParameterError(f"arm.angle_min = {self.angle_min:g} rad must be below arm.angle_max = {self.angle_max:g} rad")
        if self.link_com > self.link_length:
            raise ParameterError(
                f"arm.link_com = {self.link_com:g} m is outside the allowed range [0, arm.link_length = {self.link_length:g}] m"
            )


@dataclass(frozen=True, kw_only=True)
class PneumaticParams(_Section):
    """Valve, tube and chamber (model_spec §5)."""

    SECTION = "pneumatics"
    sonic_conductance: float = _p("m^3/(s Pa)", 1e-12, 1e-5, "ISO 6358 sonic conductance C of valve plus tube")
    critical_pressure_ratio: float = _p("", 0.0, 0.99, "ISO 6358 critical pressure ratio b")
    laminar_ratio: float = _p("", 0.9, 0.999999, "pressure ratio above which the flow is linear (laminar branch)")
    reference_density: float = _p("kg/m^3", 0.1, 10.0, "ISO 6358 reference density rho0")
    reference_temperature: float = _p("K", 200.0, 400.0, "ISO 6358 reference temperature T0")
    gas_temperature: float = _p("K", 200.0, 400.0, "air temperature T (no thermal state)")
    gas_constant: float = _p("J/(kg K)", 100.0, 1000.0, "specific gas constant of air R")
    polytropic_index: float = _p("", 1.0, 1.4, "polytropic index n (1 isothermal, 1.4 adiabatic)")
    atmospheric_pressure: float = _p("Pa", 5e4, 1.2e5, "atmospheric pressure")
    valve_time_constant: float = _p("s", 1e-4, 1.0, "first-order lag of the proportional valve, tau_v")
    valve_dead_time: float = _p("s", 0.0, 0.5, "dead time of the valve (and tube), L_v")
    dead_volume: float = _p("m^3", 0.0, 1e-3, "dead volume per side (tube, fittings), V_dead")
    max_pressure: float = _p("Pa", 1e4, 1e6, "highest gauge pressure the valve can deliver, P_max")

    def _check(self):
        if self.laminar_ratio <= self.critical_pressure_ratio:
            raise ParameterError(
                f"pneumatics.laminar_ratio = {self.laminar_ratio:g} must be above "
                f"pneumatics.critical_pressure_ratio = {self.critical_pressure_ratio:g}"
            )


@dataclass(frozen=True, kw_only=True)
class BrakeParams(_Section):
    """MR brake LORD MRB-2107-3 and its drive (model_spec §7)."""

    SECTION = "brake"
    max_torque: float = _p("N m", 0.01, 100.0, "torque at full command, T_max")
    off_torque: float = _p("N m", 0.0, 10.0, "off-state (zero-field) torque, T_off")
    coil_time_constant: float = _p("s", 1e-5, 1.0, "first-order lag of the yield torque (coil/field), tau_c")
    viscous_coefficient: float = _p("N m s/rad", 0.0, 10.0, "viscous part of the Bingham law, c_v")
    max_voltage: float = _p("V", 0.1, 24.0, "command voltage for full torque")
    torque_map: str = _choice(("linear", "table"), "command-voltage to torque map")
    map_voltage: tuple = _table("V", 0.0, 24.0, "measured map: voltages, increasing (torque_map = table)")
    map_torque: tuple = _table("N m", 0.0, 100.0, "measured map: total torques at map_voltage, non-decreasing")
    driver: str = _choice(("voltage", "current"), "brake drive: plain voltage drive with the coil lag tau_c, or a PI current-controlled driver")
    coil_resistance: float = _p("ohm", 0.01, 1000.0, "coil resistance R (driver = current)", open_lo=True)
    coil_inductance: float = _p("H", 1e-6, 100.0, "coil inductance L (driver = current)")
    rated_current: float = _p("A", 1e-3, 100.0, "coil current giving T_max (driver = current)")
    supply_voltage: float = _p("V", 0.1, 1000.0, "driver supply: the coil voltage is limited to +-supply_voltage (over-excitation limit)")
    current_gain_p: float = _p("V/A", 0.0, 1e5, "proportional gain of the PI current loop")
    current_gain_i: float = _p("V/(A s)", 0.0, 1e8, "integral gain of the PI current loop")

    def _check(self):
        if self.off_torque >= self.max_torque:
            raise ParameterError(f"brake.off_torque = {self.off_torque:g} N m must be below brake.max_torque = {self.max_torque:g} N m")
        if self.torque_map == "table":
            v, t = self.map_voltage, self.map_torque
            if len(v) < 2 or len(v) != len(t):
                raise ParameterError(
                    f"brake.map_voltage and brake.map_torque must be lists of equal length >= 2 for torque_map = table "
                    f"(got {len(v)} and {len(t)})"
                )
            if any(b <= a for a, b in zip(v, v[1:])):
                raise ParameterError(f"brake.map_voltage = {list(v)} must be strictly increasing")
            if any(b < a for a, b in zip(t, t[1:])):
                raise ParameterError(f"brake.map_torque = {list(t)} must be non-decreasing")
            if v[0] != 0.0 or abs(v[-1] - self.max_voltage) > 1e-12:
                raise ParameterError(f"brake.map_voltage = {list(v)} must run from 0 to brake.max_voltage = {self.max_voltage:g} V")

    def yield_map(self) -> tuple[list[float], list[float]]:
        """(voltage, yield torque above T_off) points of the drive map; linear: two points."""
        if self.torque_map == "linear":
            return [0.0, self.max_voltage], [0.0, self.max_torque - self.off_torque]
        ty = [max(0.0, min(t, self.max_torque) - self.off_torque) for t in self.map_torque]
        return list(self.map_voltage), ty


@dataclass(frozen=True, kw_only=True)
class SensorParams(_Section):
    """Encoder, load cells and pressure sensors."""

    SECTION = "sensors"
    encoder_resolution: float = _p("rad", 0.0, 0.1, "encoder quantum (0: ideal)")
    velocity: str = _choice(("true", "difference"), "velocity estimate: true sampled rate, or backward difference of the encoder")
    angle_noise: float = _p("rad", 0.0, 0.1, "standard deviation of additive angle noise")
    force_noise: float = _p("N", 0.0, 100.0, "standard deviation of additive load-cell noise")
    pressure_noise: float = _p("Pa", 0.0, 1e5, "standard deviation of additive pressure-sensor noise")
    seed: int = _p("", 0, 2**63 - 1, "seed of the sensor noise", integer=True)


@dataclass(frozen=True, kw_only=True)
class ControllerParams(_Section):
    """Controllers: pressure feed-forward and brake law (model_spec §4, §8)."""

    SECTION = "controller"
    sample_period: float = _p("s", 1e-5, 0.1, "control sample period (sample-and-hold)", open_lo=True)
    # the registered brake laws (pamarm.control.registry), a live view: a law registered later is a choice too
    law: str = _choice(LAW_NAMES, "brake law (model_spec §8, §10)")
    dissipation_section: float = _p("rad", 0.0, math.pi, "dissipation section theta_alpha", open_lo=True)
    denominator: str = _choice(("section", "remaining"), "denominator D of eq (13): theta_alpha, or the remaining angle")
    remaining_floor: float = _p("rad", 1e-6, 1.0, "floor delta of the remaining-angle denominator")
    spring: str = _choice(("loaded", "sum"), "K of eq (13): the loaded muscle's (paper) or K1 + K2 (physical)")
    load_model: str = _choice(("full", "paper"), "F_L of eq (9): full gravity torque, or the paper's m g l sin(theta)/r")
    paper_load_mass: float = _p("kg", 0.0, 100.0, "mass m of the paper's F_L = m g l sin(theta)/r (load_model = paper)")
    inertia: float = _p("kg m^2", 0.0, 100.0, "inertia used in W_k of eq (1); 0: the plant's inertia")
    stiffness_floor: float = _p("N/m", 1e-6, 1e6, "lower bound of K_i = Ka_i P_i in W_e (zero-pressure guard)")
    constant_torque: float = _p("N m", 0.0, 100.0, "torque T_c of the constant law (clipped to T_max)")
    constant_window: str = _choice(("always", "section"), "constant law: on from the start, or once theta >= theta_d - theta_alpha")
    skyhook_damping: float = _p("N m s/rad", 0.0, 1000.0, "skyhook gain c_sky: tau = min(T_max, c_sky |omega|)")
    bangbang_torque: float = _p("N m", 0.0, 100.0, "torque T_bb of the bang-bang law while moving away from the target")
    lqr_angle_weight: float = _p("N^2 m^2/rad^2", 1e-6, 1e9, "clipped-optimal: LQR weight q_theta on the angle error", open_lo=True)
    lqr_speed_weight: float = _p("N^2 m^2 s^2/rad^2", 0.0, 1e9, "clipped-optimal: LQR weight q_omega on the speed")
    clipped_mode: str = _choice(("continuous", "switching"), "clipped-optimal: tau = |u_d| when dissipative, or Dyke's on/off with the estimated torque")
    gaussian_width: float = _p("rad", 1e-4, 2.0, "position-shaped law: width sigma of the Gaussian in e = theta - theta_d")
    gaussian_torque: float = _p("N m", 0.0, 100.0, "position-shaped law: peak torque T_g at the target")


@dataclass(frozen=True, kw_only=True)
class TaskParams(_Section):
    """The step task (paper §7.1)."""

    SECTION = "task"
    target: float = _p("rad", -math.pi, math.pi, "desired angle theta_d")
    stiffness: float = _p("N m/rad", 1e-3, 1e3, "desired joint stiffness S_d")
    load: float = _p("N", 0.0, 1000.0, "weight of the load at the link tip")
    initial_angle: float = _p("rad", -math.pi, math.pi, "angle at rest before the step")
    initial_pressure: str = _choice(("hold", "zero"), "initial pressures: the controller's set for the initial angle, or zero")


#: Fixed-step schemes (``sim.scheme``, docs/performance.md): ``midpoint`` is second order (the default,
#: at one step per control period), ``euler`` the first-order semi-implicit Euler of earlier versions.
SCHEMES = ("midpoint", "euler")


@dataclass(frozen=True, kw_only=True)
class SimParams(_Section):
    """Integration settings."""

    SECTION = "sim"
    dt: float = _p("s", 0.0, 0.01, "integration step", open_lo=True)
    duration: float = _p("s", 0.0, 3600.0, "simulated horizon after the step command", open_lo=True)
    integrator: str = _choice(("fixed", "reference"), "integration path")
    scheme: str = _choice(SCHEMES, "fixed-step scheme: second-order midpoint (Moreau-Verlet), or the first-order semi-implicit Euler")
    reference_method: str = _choice(("Radau", "LSODA", "BDF"), "solve_ivp method of the reference integrator")
    reference_rtol: float = _p("", 1e-12, 1e-3, "relative tolerance of the reference integrator")
    settle_band: float = _p("rad", 1e-6, 1.0, "half-width of the settling band")


@dataclass(frozen=True, kw_only=True)
class SafetyParams(_Section):
    """Command limits, watchdog and safe state of the real-time runtime (``pamarm run``)."""

    SECTION = "safety"
    min_pressure_command: float = _p("Pa", 0.0, 1e6, "lowest gauge pressure ever commanded to a valve")
    max_pressure_command: float = _p("Pa", 0.0, 1e6, "highest gauge pressure ever commanded to a valve")
    max_brake_command: float = _p("V", 0.0, 24.0, "highest brake command voltage ever issued")
    frame_timeout: float = _p("s", 1e-5, 1.0, "a sensor frame this late after its due time is missing", open_lo=True)
    max_deadline_misses: int = _p("", 1, 100000, "this many deadline misses in a row trip the watchdog", integer=True)
    frozen_frames: int = _p("", 0, 1000000, "this many frames with bit-identical analog readings trip the watchdog (0: off)",
                            integer=True)
    angle_margin: float = _p("rad", 0.0, 1.0, "encoder readings beyond the end stops by more than this are out of range")
    max_force_reading: float = _p("N", 1.0, 1e5, "load-cell readings beyond +-this are out of range")
    min_pressure_reading: float = _p("Pa", -1e5, 0.0, "pressure readings below this gauge pressure are out of range")
    max_pressure_reading: float = _p("Pa", 1e4, 2e6, "pressure readings above this gauge pressure are out of range")
    safe_valves: str = _choice(("hold", "vent"), "valves in the safe state: hold the last safe pressures, or vent to 0")
    safe_brake_command: float = _p("V", 0.0, 24.0, "brake command voltage in the safe state (brake.max_voltage: fully on)")
    command_timeout: float = _p("s", 1e-4, 10.0, "the rig enters its own safe state when no command arrives for this long")

    def _check(self):
        if self.min_pressure_command > self.max_pressure_command:
            raise ParameterError(
                f"safety.min_pressure_command = {self.min_pressure_command:g} Pa must not exceed "
                f"safety.max_pressure_command = {self.max_pressure_command:g} Pa"
            )
        if self.safe_brake_command > self.max_brake_command:
            raise ParameterError(
                f"safety.safe_brake_command = {self.safe_brake_command:g} V is outside the allowed range "
                f"[0, safety.max_brake_command = {self.max_brake_command:g}] V"
            )


SECTIONS: dict[str, type] = {
    cls.SECTION: cls
    for cls in (MuscleParams, ArmParams, PneumaticParams, BrakeParams, SensorParams, ControllerParams, TaskParams, SimParams,
                SafetyParams)
}


@dataclass(frozen=True, kw_only=True)
class Rig:
    """A complete, validated rig: physics, sensors, controller and task."""

    muscle: MuscleParams
    arm: ArmParams
    pneumatics: PneumaticParams
    brake: BrakeParams
    sensors: SensorParams
    controller: ControllerParams
    task: TaskParams
    sim: SimParams
    safety: SafetyParams

    def __post_init__(self):
        self._check()

    def _check(self):
        s, c, t, a = self.sim, self.controller, self.task, self.arm
        if s.dt > c.sample_period * (1 + 1e-12):
            raise ParameterError(
                f"sim.dt = {s.dt:g} s is larger than controller.sample_period = {c.sample_period:g} s; "
                f"allowed: 0 < dt <= sample_period"
            )
        ratio = c.sample_period / s.dt
        if abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise ParameterError(
                f"sim.dt = {s.dt:g} s must divide controller.sample_period = {c.sample_period:g} s into a whole number of steps"
            )
        if not self.inertia > 0.0:
            raise ParameterError(
                f"the arm's inertia arm.link_inertia_com + arm.link_mass * arm.link_com^2 + load mass * "
                f"arm.link_length^2 = {self.inertia:g} kg m^2; allowed: > 0 (give the link a mass or an inertia)"
            )
        for name in ("target", "initial_angle"):
            v = getattr(t, name)
            if not a.angle_min <= v <= a.angle_max:
                raise ParameterError(
                    f"task.{name} = {v / RAD_PER_DEG:g} deg is outside the movable range "
                    f"[{a.angle_min / RAD_PER_DEG:g}, {a.angle_max / RAD_PER_DEG:g}] deg"
                )
        if self.safety.max_brake_command > self.brake.max_voltage + 1e-12:
            raise ParameterError(
                f"safety.max_brake_command = {self.safety.max_brake_command:g} V is outside the allowed range "
                f"[0, brake.max_voltage = {self.brake.max_voltage:g}] V"
            )
        if t.target <= t.initial_angle:
            raise ParameterError(
                f"task.target = {t.target / RAD_PER_DEG:g} deg must be above task.initial_angle = {t.initial_angle / RAD_PER_DEG:g} deg: "
                f"the task is an upward step (the paper's lift), and the brake laws' sections assume it"
            )
        periods = s.duration / c.sample_period
        if abs(periods - round(periods)) > 1e-6 * max(periods, 1.0) or round(periods) < 1:
            raise ParameterError(
                f"sim.duration = {s.duration:g} s must be a whole multiple (at least 1) of "
                f"controller.sample_period = {c.sample_period:g} s (the controller runs in whole samples)"
            )
        if c.dissipation_section > t.target - t.initial_angle + 1e-12:
            raise ParameterError(
                f"controller.dissipation_section = {c.dissipation_section / RAD_PER_DEG:g} deg is outside the allowed range "
                f"(0, theta_d - theta_0 = {(t.target - t.initial_angle) / RAD_PER_DEG:g}] deg"
            )

    # convenience -----------------------------------------------------------------------------
    @property
    def load_mass(self) -> float:
        return self.task.load / self.arm.gravity if self.arm.gravity > 0 else 0.0

    @property
    def inertia(self) -> float:
        """I = I_G + M2 l'G² + m_L l² (model_spec §6)."""
        a = self.arm
        return a.link_inertia_com + a.link_mass * a.link_com**2 + self.load_mass * a.link_length**2

    @property
    def gravity_moment(self) -> float:
        """(M2 g l'G + m_L g l): the gravity torque is this times sin(theta) (model_spec §4)."""
        a = self.arm
        return a.link_mass * a.gravity * a.link_com + self.task.load * a.link_length

    def to_dict(self) -> dict:
        return {name: getattr(self, name).to_dict() for name in SECTIONS}

    def replace(self, **changes: dict) -> "Rig":
        """A new rig with some fields of some sections changed: ``rig.replace(task={"target": 1.0})``."""
        d = self.to_dict()
        for section, fields_ in changes.items():
            if section not in d:
                raise ParameterError(f"unknown section {section!r}; known: {', '.join(SECTIONS)}")
            for k, v in fields_.items():
                if k not in {f.name for f in dataclasses.fields(SECTIONS[section])}:
                    raise ParameterError(
                        f"unknown key {section}.{_printable(str(k))}; known keys of [{section}]: "
                        f"{', '.join(f.name for f in dataclasses.fields(SECTIONS[section]))}"
                    )
                d[section][k] = v
        return rig_from_dict(d)


def _printable(name: str) -> str:
    """A key as typed, or quoted with escapes if it holds control characters (one-line messages)."""
    return name if name.isprintable() else repr(name)


def rig_from_dict(data: dict) -> Rig:
    """Build a :class:`Rig` from nested dicts, strictly (unknown and missing keys are errors)."""
    if not isinstance(data, dict):
        raise ParameterError(f"a rig must be a table of sections, got {type(data).__name__}")
    unknown = set(data) - set(SECTIONS)
    if unknown:
        raise ParameterError(f"unknown section [{_printable(sorted(unknown)[0])}]; known sections: {', '.join(SECTIONS)}")
    missing = [s for s in SECTIONS if s not in data]
    if missing:
        raise ParameterError(f"missing section [{missing[0]}]")
    sections = {}
    for name, cls in SECTIONS.items():
        table = data[name]
        if not isinstance(table, dict):
            raise ParameterError(f"[{name}] must be a table of keys, got {type(table).__name__}")
        fields_ = {f.name: f for f in dataclasses.fields(cls)}
        extra = sorted(set(table) - set(fields_))
        if extra:
            raise ParameterError(f"unknown key {name}.{_printable(extra[0])}; known keys of [{name}]: {', '.join(fields_)}")
        absent = [k for k, f in fields_.items() if k not in table and not f.metadata.get("table")]
        if absent:
            f = fields_[absent[0]]
            allowed = f"one of {', '.join(f.metadata['choices'])}" if "choices" in f.metadata else _fmt_range(f.metadata)
            raise ParameterError(f"missing key {name}.{absent[0]} ({f.metadata['doc']}; allowed {allowed})")
        sections[name] = cls(**table)
    return Rig(**sections)


def parameter_info() -> list[dict]:
    """Every parameter's key, unit, allowed range or choices and description (for docs and the CLI)."""
    rows = []
    for name, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            m = f.metadata
            allowed = ", ".join(m["choices"]) if "choices" in m else _fmt_range(m)
            rows.append({"key": f"{name}.{f.name}", "unit": m["unit"], "allowed": allowed, "doc": m["doc"]})
    return rows


def field_metadata(key: str, label: str | None = None) -> dict:
    """The metadata (unit, bounds or choices, doc) of ``section.key``; a :class:`ParameterError`
    naming ``label`` (default: the key) and the known sections or keys if there is none."""
    label = key if label is None else label
    if "." not in key:
        raise ParameterError(f"{label}: expected section.key, e.g. brake.coil_time_constant")
    section, name = key.split(".", 1)
    if section not in SECTIONS:
        raise ParameterError(f"{label}: unknown section {section!r}; known: {', '.join(SECTIONS)}")
    fields_ = {f.name: f for f in dataclasses.fields(SECTIONS[section])}
    if name not in fields_:
        raise ParameterError(f"{label}: unknown key {key}; known keys of [{section}]: {', '.join(fields_)}")
    return fields_[name].metadata


def coerce_override(key: str, text: str) -> Any:
    """Parse the VALUE of ``--set section.key=VALUE`` into the field's type."""
    if "." not in key:
        raise ParameterError(f"--set {key}={text}: expected section.key=value, e.g. brake.coil_time_constant=0.005")
    meta = field_metadata(key, f"--set {key}")
    if "choices" in meta:
        return text
    if meta.get("table"):
        try:
            return [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise ParameterError(f"--set {key}={text}: expected comma-separated numbers ({meta['unit']})") from None
    try:
        value = float(text)
    except ValueError:
        raise ParameterError(f"--set {key}={text}: expected a number in {_fmt_range(meta)}") from None
    if meta.get("integer") and value.is_integer():
        return int(value)
    return value
