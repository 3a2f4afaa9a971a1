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

from pamarm._text import excerpt, number_text, parse_float, parse_int, printable
from pamarm.control.registry import LAW_NAMES
from pamarm.errors import PamarmError, ParameterError  # noqa: F401 (re-exported: pamarm.params.PamarmError)
from pamarm.units import RAD_PER_DEG

#: At most this many integration steps per control sample (sim.dt >= sample_period / this). Far
#: beyond any useful resolution (the default is 5), it keeps the step counts of a run within the
#: integers the compiled kernel counts with: sim.dt = 1e-300 would otherwise pass its range check
#: and fail inside the kernel.
MAX_STEPS_PER_SAMPLE = 1_000_000


def _p(unit: str, lo: float, hi: float, doc: str, *, integer: bool = False, open_lo: bool = False,
       models: tuple[str, ...] | None = None):
    """A number; with ``models`` it is a key of those muscle models only (absent, None, otherwise)."""
    meta = {"unit": unit, "bounds": (lo, hi), "doc": doc, "integer": integer, "open_lo": open_lo}
    if models:
        return field(default=None, metadata={**meta, "models": models})
    return field(metadata=meta)


def _choice(choices: tuple[str, ...], doc: str, *, models: tuple[str, ...] | None = None):
    if models:
        return field(default=None, metadata={"unit": "", "choices": choices, "doc": doc, "models": models})
    return field(metadata={"unit": "", "choices": choices, "doc": doc})


def _table(unit: str, lo: float, hi: float, doc: str, *, models: tuple[str, ...] | None = None):
    meta = {"unit": unit, "bounds": (lo, hi), "doc": doc, "table": True}
    if models:
        meta["models"] = models
    return field(default=(), metadata=meta)


def _fmt_range(meta: dict) -> str:
    lo, hi = meta["bounds"]
    left = "(" if meta.get("open_lo") else "["
    unit = f" {meta['unit']}" if meta["unit"] else ""
    if meta.get("integer"):  # exact: the largest seed is 9223372036854775807, not 9.22337e+18
        return f"{left}{int(lo)}, {int(hi)}]{unit}"
    return f"{left}{lo:g}, {hi:g}]{unit}"


def _check_number(section: str, name: str, value: Any, meta: dict) -> float | int:
    key = f"{section}.{name}"
    unit = f" {meta['unit']}" if meta["unit"] else ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{key} = {excerpt(value)}: expected a number in {_fmt_range(meta)}, "
                             f"got {type(value).__name__}")
    if meta.get("integer"):
        if isinstance(value, float) and not value.is_integer():
            raise ParameterError(f"{key} = {excerpt(value)}: expected an integer in {_fmt_range(meta)}")
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(f"{key} = {value}{unit} is not finite; allowed range {_fmt_range(meta)}")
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
        raise ParameterError(f"{key} = {number_text(value)}{unit} is outside the allowed range {_fmt_range(meta)}{in_deg}")
    return value


def _validate(obj) -> None:
    section = obj.SECTION
    for f in dataclasses.fields(obj):
        meta = f.metadata
        value = getattr(obj, f.name)
        key = f"{section}.{f.name}"
        if value is None and f.default is None:  # a key of another muscle model, absent
            continue
        if "choices" in meta:
            if value not in meta["choices"]:
                raise ParameterError(f"{key} = {excerpt(value)} is not one of {', '.join(meta['choices'])}")
        elif meta.get("table"):
            if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
                raise ParameterError(f"{key} = {excerpt(value)}: expected a list of numbers in {_fmt_range(meta)}")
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
            if v is None:
                continue
            if f.metadata.get("table"):
                if len(v) == 0:
                    continue
                v = list(v)
            out[f.name] = v
        return out


#: The muscle models (docs/muscles.md): the paper's straight-fibre muscle, a braided McKibben
#: muscle (Chou–Hannaford with the Tondu–Lopez factor), and a measured or digitised force map.
MUSCLE_MODELS = ("straight_fibre", "mckibben", "table")
_SF, _MK, _TB = ("straight_fibre",), ("mckibben",), ("table",)

from pamarm.models.force_map_data import (  # noqa: E402, F401 (re-exported: the map's limits are validated here)
    MAP_MAX_GAP, MAP_MIN_CURVES, MAP_MIN_POINTS, MAP_TAPER, ForceMapCurve, force_map_coverage, force_map_curves,
    force_map_weights)


@dataclass(frozen=True, kw_only=True)
class MuscleParams(_Section):
    """The muscles: one of :data:`MUSCLE_MODELS` and its keys (model_spec §3, docs/muscles.md).

    Keys marked with ``models`` in their metadata belong to those models only: they must be given
    for the chosen model and must be absent otherwise. A rig file without ``model`` predates the
    key and means ``straight_fibre``, the only model there was.
    """

    SECTION = "muscle"
    model: str = field(default="straight_fibre", metadata={
        "unit": "", "choices": MUSCLE_MODELS,
        "doc": "muscle model: the paper's straight-fibre muscle, a braided McKibben muscle, or a measured force map"})
    # straight_fibre (paper Table 1, model_spec §3)
    segment_length: float = _p("m", 0.005, 1.0, "fibre length between cap and ring, l0", open_lo=True, models=_SF)
    n_segments: int = _p("", 1, 20, "segments in series (rings + 1)", integer=True, models=_SF)
    rest_radius: float = _p("m", 1e-3, 0.1, "rest radius r0 = d0/2 (inner radius for mckibben and table)")
    wall_thickness: float = _p("m", 1e-5, 0.01, "rubber thickness t", models=_SF)
    elastic_modulus: float = _p("Pa", 1e4, 1e8, "rubber elastic modulus E", models=_SF)
    rubber_law: str = _choice(("linear", "plane_strain", "neo_hookean"), "rubber strain-energy law", models=_SF)
    profile: str = _choice(("arc", "sine"), "assumed meridian shape of a bulging segment", models=_SF)
    # mckibben (Chou–Hannaford / Tondu–Lopez) and table
    rest_length: float = _p("m", 0.01, 5.0, "active length at rest (zero contraction), l0", models=_MK + _TB)
    braid_angle: float = _p("rad", 5.0 * RAD_PER_DEG, 50.0 * RAD_PER_DEG, "braid angle to the muscle's axis at rest, alpha0", models=_MK)
    end_factor: float = _p("", 0.5, 3.0, "Tondu-Lopez end-effect factor k in (1 - k eps)^2 (1: Chou-Hannaford)",
                           models=_MK)
    bladder_force: float = _p("N", 0.0, 1e4, "bladder resistance at zero contraction, F_b (threshold pressure F_b/a(0))",
                              models=_MK)
    bladder_stiffness: float = _p("N/m", 0.0, 1e6, "bladder stiffness along the contraction, k_b: b = F_b + k_b x",
                                  models=_MK)
    # table (a measured or digitised force map; docs/muscles.md)
    map_pressure: tuple = _table("Pa", 0.0, 1e7, "force map: gauge pressure of each point (read from force_map)",
                                 models=_TB)
    map_contraction: tuple = _table("", -0.5, 0.95, "force map: contraction ratio of each point", models=_TB)
    map_force: tuple = _table("N", 0.0, 1e6, "force map: measured force of each point (0: slack)", models=_TB)
    map_tolerance: float = _p("", 1e-6, 1.0, "largest misfit of F = a(eps) P - b(eps) to the map, over its largest force",
                              models=_TB)
    # every model
    fibre_stiffness: float = _p("N/m", 1e3, 1e9, "stiffness of the fibres below the table's contraction range, k_f")
    muscles_per_side: int = _p("", 1, 10, "muscles in parallel on each side, n_p (sharing one valve)", integer=True)
    eps_min: float = _p("", 1e-6, 0.05, "lowest tabulated contraction ratio")
    eps_max: float = _p("", 0.1, 0.95, "highest tabulated contraction ratio (clamp)")
    # each point costs about 0.5-1 ms to build (the old bound, 100,000, meant 100 s before the first
    # step); 2,000 and 10,000 points give the paper case's J_v within 7e-8 (relative): more buy nothing
    table_points: int = _p("", 50, 10000, "points of the uniform contraction table", integer=True)

    def _check(self):
        for f in dataclasses.fields(self):
            models = f.metadata.get("models")
            if not models:
                continue
            value = getattr(self, f.name)
            present = value is not None and value != ()
            if self.model in models:
                if not present:
                    m = f.metadata
                    allowed = f"one of {', '.join(m['choices'])}" if "choices" in m else _fmt_range(m)
                    raise ParameterError(f"missing key muscle.{f.name} of muscle.model = {self.model} "
                                         f"({m['doc']}; allowed {allowed})")
            elif present:
                raise ParameterError(f"muscle.{f.name} is a key of muscle.model = {' or '.join(models)}, not of "
                                     f"muscle.model = {self.model}; remove it (or choose that model)")
        if self.eps_min >= self.eps_max:
            raise ParameterError(f"muscle.eps_min = {self.eps_min:g} must be below muscle.eps_max = {self.eps_max:g}")
        if self.model == "straight_fibre":
            if self.profile == "arc" and self.eps_max >= 1.0 - 2.0 / math.pi:
                raise ParameterError(
                    f"muscle.eps_max = {self.eps_max:g} is outside the allowed range for profile 'arc': "
                    f"below 1 - 2/pi = {1 - 2 / math.pi:.4f}"
                )
        elif self.model == "mckibben":
            limit = max(0.0, 1.0 - 1.0 / (math.sqrt(3.0) * math.cos(self.braid_angle))) / self.end_factor
            if self.eps_max > limit * (1.0 + 1e-9):
                raise ParameterError(
                    f"muscle.eps_max = {self.eps_max:g} is beyond the McKibben muscle's maximum contraction "
                    f"(1 - 1/(sqrt(3) cos alpha0))/k = {limit:.6g} (muscle.braid_angle = {self.braid_angle / RAD_PER_DEG:.4g} deg, "
                    f"muscle.end_factor = {self.end_factor:g}); allowed: eps_max <= {limit:.6g}")
        elif self.model == "table":
            curves = force_map_curves(self.map_pressure, self.map_contraction, self.map_force)
            lo, hi = force_map_coverage(curves)
            if self.eps_min < lo or self.eps_max > hi:
                raise ParameterError(
                    f"muscle.eps_min = {self.eps_min:g} and muscle.eps_max = {self.eps_max:g} must lie inside the "
                    f"contraction range the force map covers with at least {MAP_MIN_CURVES} pulling pressure curves, "
                    f"[{lo:g}, {hi:g}]")
            # the count of curves in the fit changes only at a curve's ends: check there and between
            cuts = sorted({self.eps_min, self.eps_max} | {x for c in curves for x in (c.lo, c.hi)
                                                            if self.eps_min < x < self.eps_max})
            for e in cuts + [0.5 * (u + v) for u, v in zip(cuts, cuts[1:])]:
                if sum(w > 0.0 for w in force_map_weights(curves, e, self.eps_min, self.eps_max)) < MAP_MIN_CURVES:
                    raise ParameterError(
                        f"muscle.map_force: the map is too sparse: at contraction {e:.4g} fewer than {MAP_MIN_CURVES} "
                        f"pressure curves pull; narrow muscle.eps_min/eps_max or add curves")

    @property
    def total_length(self) -> float:
        """Length of the muscle at zero contraction (straight fibre: n_seg · l0; the others: rest_length)."""
        if self.model == "straight_fibre":
            return self.n_segments * self.segment_length
        return self.rest_length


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
                raise ParameterError(f"brake.map_voltage = {excerpt(list(v))} must be strictly increasing")
            if any(b < a for a, b in zip(t, t[1:])):
                raise ParameterError(f"brake.map_torque = {excerpt(list(t))} must be non-decreasing")
            if v[0] != 0.0 or abs(v[-1] - self.max_voltage) > 1e-12:
                raise ParameterError(f"brake.map_voltage = {excerpt(list(v))} must run from 0 to "
                                     f"brake.max_voltage = {self.max_voltage:g} V")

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
    """Command limits, watchdog and safe state of the real-time runtime (``pamarm run``).

    The timing keys come from the rig's hazard budget (:func:`pamarm.runtime.safety.hazard_budget`,
    derived in the rig's README): how long the rig may go without a fresh sensor frame or a fresh
    command before anything unsafe can happen."""

    SECTION = "safety"
    min_pressure_command: float = _p("Pa", 0.0, 1e6, "lowest gauge pressure ever commanded to a valve")
    max_pressure_command: float = _p("Pa", 0.0, 1e6, "highest gauge pressure ever commanded to a valve")
    max_brake_command: float = _p("V", 0.0, 24.0, "highest brake command voltage ever issued")
    profile: str = _choice(("budget", "strict"), "watchdog profile: budget (late frames survived within the hazard "
                                                 "budget) or strict (for a real-time kernel)")
    frame_timeout: float = _p("s", 1e-5, 1.0, "budget profile: the next sensor frame may be this late after its due "
                                               "time before the watchdog trips", open_lo=True)
    max_deadline_misses: int = _p("", 1, 100000, "budget profile: this many samples in a row without a command in "
                                                 "time (late or skipped) trip the watchdog", integer=True)
    strict_frame_timeout: float = _p("s", 1e-5, 1.0, "strict profile: a sensor frame this late after its due time "
                                                      "trips the watchdog", open_lo=True)
    strict_max_deadline_misses: int = _p("", 1, 100000, "strict profile: this many deadline misses in a row trip "
                                                        "the watchdog", integer=True)
    frozen_frames: int = _p("", 0, 1000000, "bit-identical analog readings over this many samples in a row trip the watchdog (0: off)",
                            integer=True)
    angle_margin: float = _p("rad", 0.0, 1.0, "encoder readings beyond the end stops by more than this are out of range")
    max_force_reading: float = _p("N", 1.0, 1e5, "load-cell readings beyond +-this are out of range")
    min_pressure_reading: float = _p("Pa", -1e5, 0.0, "pressure readings below this gauge pressure are out of range")
    max_pressure_reading: float = _p("Pa", 1e4, 2e6, "pressure readings above this gauge pressure are out of range")
    safe_valves: str = _choice(("hold", "vent"), "valves in the safe state: hold the last safe pressures, or vent to 0")
    safe_brake_command: float = _p("V", 0.0, 24.0, "brake command voltage in the safe state (brake.max_voltage: fully on)")
    command_timeout: float = _p("s", 1e-4, 10.0, "the rig enters its own safe state when no command arrives for this long")

    @property
    def watchdog_timeout(self) -> float:
        """The frame timeout of the selected profile [s]."""
        return self.strict_frame_timeout if self.profile == "strict" else self.frame_timeout

    @property
    def watchdog_misses(self) -> int:
        """The consecutive-miss limit of the selected profile."""
        return self.strict_max_deadline_misses if self.profile == "strict" else self.max_deadline_misses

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
        check_steps_per_sample(s.dt, c.sample_period)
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
    """A key as typed, or quoted with escapes if it holds control characters (one-line messages);
    a long one is cut."""
    return name if name.isprintable() and len(name) <= 60 else excerpt(name)


def check_steps_per_sample(dt: float, sample_period: float) -> None:
    """Refuse a step so small that a control sample would need more than
    :data:`MAX_STEPS_PER_SAMPLE` steps (checked before any count is formed from the ratio)."""
    if not dt * MAX_STEPS_PER_SAMPLE >= sample_period * (1 - 1e-12):
        raise ParameterError(
            f"sim.dt = {dt:g} s would take {sample_period / dt:.3g} steps per controller.sample_period = "
            f"{sample_period:g} s; allowed: at most {MAX_STEPS_PER_SAMPLE:,} steps per sample "
            f"(sim.dt >= {sample_period / MAX_STEPS_PER_SAMPLE:g} s)"
        )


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
        # a key with a default (a list table, a key of another muscle model) may be absent
        absent = [k for k, f in fields_.items() if k not in table and f.default is dataclasses.MISSING]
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
    label = printable(key if label is None else label, 120)
    if "." not in key:
        raise ParameterError(f"{label}: expected section.key, e.g. brake.coil_time_constant")
    section, name = key.split(".", 1)
    if section not in SECTIONS:
        raise ParameterError(f"{label}: unknown section {excerpt(section)}; known: {', '.join(SECTIONS)}")
    fields_ = {f.name: f for f in dataclasses.fields(SECTIONS[section])}
    if name not in fields_:
        raise ParameterError(f"{label}: unknown key {section}.{_printable(name)}; known keys of [{section}]: "
                             f"{', '.join(fields_)}")
    return fields_[name].metadata


def coerce_override(key: str, text: str) -> Any:
    """Parse the VALUE of ``--set section.key=VALUE`` into the field's type: a choice as given, an
    integer field exactly (``sensors.seed=9223372036854775807``), a number in plain ASCII notation
    (``1_0`` and full-width digits are refused, as TOML refuses them)."""
    shown = f"--set {printable(key, 120)}={printable(text, 80)}"
    if "." not in key:
        raise ParameterError(f"{shown}: expected section.key=value, e.g. brake.coil_time_constant=0.005")
    meta = field_metadata(key, f"--set {key}")
    if "choices" in meta:
        return text
    if meta.get("table"):
        try:
            return [parse_float(v.strip()) for v in text.split(",") if v.strip()]
        except ValueError:
            raise ParameterError(f"{shown}: expected comma-separated numbers ({meta['unit']})") from None
    if meta.get("integer"):
        try:
            return parse_int(text)
        except ValueError:
            try:
                return parse_float(text)  # 2.5, nan: the range check names what is allowed
            except ValueError:
                pass
            raise ParameterError(f"{shown}: expected an integer in {_fmt_range(meta)}") from None
    try:
        return parse_float(text)
    except ValueError:
        raise ParameterError(f"{shown}: expected a number in {_fmt_range(meta)}") from None
