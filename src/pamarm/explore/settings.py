"""What the explorer's controls mean: each control's rig key, display unit, bounds and slider range,
and the conversion of the page's settings into the options of ``pamarm simulate``.

The page runs exactly what its command line says: its settings become an ``argparse.Namespace`` of
``pamarm simulate``'s options (a setting left at the rig's value is not given at all), and the
rig is built from it by the CLI's own :func:`pamarm.commands.common.rig_changes`. So the metrics the
page shows are those of ``pamarm simulate --json`` with the options it displays. No Panel here: this
module imports without the explore extra and is unit-tested on its own.
"""

from __future__ import annotations

import argparse
import math
import shlex
from dataclasses import dataclass, field
from decimal import Decimal

from pamarm.commands.common import rig_changes
from pamarm._laws import free_parameters, law_description, law_names, uses_section
from pamarm.params import Rig, field_metadata
from pamarm.units import RAD_PER_DEG


@dataclass(frozen=True)
class Control:
    """One numeric control: a rig key shown in a display unit (display = SI value x ``scale``).

    ``option`` is the ``pamarm simulate`` option that sets it (``theta_alpha``, ``target``,
    ``stiffness``, ``load``: typed in the display unit), or ``None`` for ``--set KEY=SI``.
    ``bounds`` are the parameter's allowed range from the rig's parameter metadata, in the display
    unit; ``soft`` is the slider's range (a typed value may go beyond it, up to ``bounds``).
    """

    name: str
    key: str
    label: str
    unit: str
    scale: float
    bounds: tuple[float, float]
    soft: tuple[float, float]
    step: float
    option: str | None = None
    doc: str = ""
    open_lo: bool = False
    #: the scale as an exact decimal (e.g. "1e3" for s to ms), so that 25 ms is sent as 0.025 s
    decimal_scale: str | None = None

    def to_si(self, display: float) -> float:
        if self.decimal_scale is not None:
            return float(Decimal(repr(float(display))) / Decimal(self.decimal_scale))
        return float(display) / self.scale

    def to_display(self, si: float) -> float:
        """The rig's SI value in the display unit, rounded to 12 significant digits (so that 60 deg
        stored as 1.0471975511965976 rad shows as 60)."""
        if self.decimal_scale is not None:
            v = float(Decimal(repr(float(si))) * Decimal(self.decimal_scale))
        else:
            v = si * self.scale
        return float(f"{v:.12g}")

    @property
    def allowed(self) -> str:
        """The allowed range as text, e.g. ``(0, 180] deg``."""
        lo, hi = self.bounds
        left = "(" if self.open_lo else "["
        return f"{left}{_short(lo)}, {_short(hi)}] {self.unit}".rstrip()


def _short(v: float) -> str:
    return f"{v:.4g}"


def _nice_step(span: float) -> float:
    """A 1-2-5 step giving about 100-250 slider positions over ``span``."""
    if not span > 0:
        return 1.0
    raw = span / 200.0
    exp = math.floor(math.log10(raw))
    for m in (1, 2, 5, 10):
        if m * 10**exp >= raw:
            return float(f"{m * 10**exp:.1e}")
    return 10.0 ** (exp + 1)


def _round_to(v: float, step: float, up: bool) -> float:
    n = math.ceil(v / step - 1e-9) if up else math.floor(v / step + 1e-9)
    return float(f"{n * step:.10g}")


def _control(rig: Rig, name: str, key: str, label: str, unit: str, scale: float, *, soft: tuple[float, float],
             option: str | None = None, decimal_scale: str | None = None) -> Control:
    meta = field_metadata(key)
    lo_si, hi_si = meta["bounds"]
    probe = Control(name, key, label, unit, scale, (0.0, 0.0), (0.0, 0.0), 1.0, option, meta["doc"],
                    bool(meta.get("open_lo")), decimal_scale)
    bounds = (probe.to_display(lo_si), probe.to_display(hi_si))
    lo, hi = max(soft[0], bounds[0]), min(soft[1], bounds[1])
    step = _nice_step(hi - lo)
    lo, hi = max(_round_to(lo, step, up=False), bounds[0]), min(_round_to(hi, step, up=True), bounds[1])
    return Control(name, key, label, unit, scale, bounds, (lo, hi), step, option, meta["doc"],
                   bool(meta.get("open_lo")), decimal_scale)


def _around(value: float, low: float, high: float, fallback: tuple[float, float]) -> tuple[float, float]:
    """Slider range ``value * low`` to ``value * high``, or ``fallback`` for a zero value."""
    return (value * low, value * high) if value > 0 else fallback


def _rig_value(rig: Rig, key: str) -> float:
    section, name = key.split(".", 1)
    return getattr(getattr(rig, section), name)


def free_parameter_controls(rig: Rig, law: str) -> tuple[Control, ...]:
    """The controls of a brake law's free parameters: theta_alpha for the laws that act inside the
    dissipation section, then the law's own (those ``pamarm tune`` tunes)."""
    out = []
    span = (rig.task.target - rig.task.initial_angle) / RAD_PER_DEG
    if uses_section(law, rig):
        out.append(_control(rig, "theta_alpha", "controller.dissipation_section", "θα dissipation section", "deg",
                            1 / RAD_PER_DEG, soft=(0.5, max(span, 1.0)), option="theta_alpha"))
    for fp in free_parameters(law):
        if fp.key == "dissipation_section":
            continue
        key = f"controller.{fp.key}"
        value = _rig_value(rig, key) * fp.scale
        soft = _around(value, 0.1, 10.0, (fp.display(fp.lower), fp.display(fp.upper))) if fp.log else \
            (fp.display(fp.lower), fp.display(fp.upper))
        out.append(_control(rig, fp.key, key, f"{fp.symbol} {field_metadata(key)['doc'].split(':')[0]}", fp.unit,
                            fp.scale, soft=soft))
    return tuple(out)


def task_controls(rig: Rig) -> tuple[Control, ...]:
    a, t = rig.arm, rig.task
    return (
        _control(rig, "target", "task.target", "θd target angle", "deg", 1 / RAD_PER_DEG,
                 soft=(max(a.angle_min, t.initial_angle) / RAD_PER_DEG, a.angle_max / RAD_PER_DEG), option="target"),
        _control(rig, "stiffness", "task.stiffness", "S_d joint stiffness", "N m/deg", RAD_PER_DEG,
                 soft=_around(t.stiffness * RAD_PER_DEG, 0.1, 5.0, (0.01, 1.0)), option="stiffness"),
        _control(rig, "load", "task.load", "load at the tip", "N", 1.0,
                 soft=(0.0, max(2.0 * t.load, 1.0)), option="load"),
    )


def calibrated_controls(rig: Rig) -> tuple[Control, ...]:
    """The calibrated assumptions the results rest on (the rig's README names them)."""
    pn, b, a = rig.pneumatics, rig.brake, rig.arm
    return (
        # ISO 6358's customary unit: 1 dm^3/(s bar) = 1e-8 m^3/(s Pa)
        _control(rig, "sonic_conductance", "pneumatics.sonic_conductance", "C sonic conductance", "dm³/(s bar)",
                 1e8, soft=_around(pn.sonic_conductance * 1e8, 0.25, 2.5, (0.01, 1.0)), decimal_scale="1e8"),
        _control(rig, "valve_time_constant", "pneumatics.valve_time_constant", "τ_v valve lag", "ms", 1e3,
                 soft=_around(pn.valve_time_constant * 1e3, 0.05, 5.0, (1.0, 100.0)), decimal_scale="1e3"),
        _control(rig, "valve_dead_time", "pneumatics.valve_dead_time", "L_v valve dead time", "ms", 1e3,
                 soft=(0.0, max(100.0, 3e3 * pn.valve_dead_time)), decimal_scale="1e3"),
        _control(rig, "coil_time_constant", "brake.coil_time_constant", "τ_c coil lag", "ms", 1e3,
                 soft=_around(b.coil_time_constant * 1e3, 0.05, 5.0, (1.0, 100.0)), decimal_scale="1e3"),
        _control(rig, "joint_damping", "arm.joint_damping", "c_j joint damping", "N m s/rad", 1.0,
                 soft=_around(a.joint_damping, 0.0, 10.0, (0.0, 0.1))),
    )


@dataclass
class Settings:
    """The page's state: the law and every numeric control's value in its display unit."""

    law: str
    values: dict[str, float] = field(default_factory=dict)


class ExplorerModel:
    """The rig as loaded once, its controls, and the conversion of settings to ``pamarm simulate``."""

    def __init__(self, rig: Rig, rig_path: str | None = None):
        self.rig = rig
        self.rig_path = rig_path
        self.laws = law_names()
        self.law_descriptions = {law: law_description(law) for law in self.laws}
        self.free = {law: free_parameter_controls(rig, law) for law in self.laws}
        self.task = task_controls(rig)
        self.calibrated = calibrated_controls(rig)
        controls: dict[str, Control] = {}
        for c in (*[c for law in self.laws for c in self.free[law]], *self.task, *self.calibrated):
            controls.setdefault(c.name, c)
        self.controls = controls
        self.initial = Settings(rig.controller.law, {n: c.to_display(_rig_value(rig, c.key)) for n, c in controls.items()})

    def initial_settings(self) -> Settings:
        return Settings(self.initial.law, dict(self.initial.values))

    def active(self, law: str) -> tuple[Control, ...]:
        """The controls that act for ``law``: its free parameters, the task, the calibrated ones."""
        return (*self.free[law], *self.task, *self.calibrated)

    def changed(self, settings: Settings) -> list[Control]:
        """The active controls whose value differs from the rig's."""
        return [c for c in self.active(settings.law) if settings.values[c.name] != self.initial.values[c.name]]

    def args(self, settings: Settings) -> argparse.Namespace:
        """The ``pamarm simulate`` options of these settings (only what differs from the rig)."""
        ns = argparse.Namespace(rig=self.rig_path, controller=None, theta_alpha=None, target=None, stiffness=None,
                                load=None, duration=None, set=[])
        if settings.law != self.initial.law:
            ns.controller = settings.law
        for c in self.changed(settings):
            value = float(settings.values[c.name])
            if c.option:
                setattr(ns, c.option, value)
            else:
                ns.set.append(f"{c.key}={_number(c.to_si(value))}")
        return ns

    def command(self, settings: Settings, *extra: str) -> list[str]:
        """``pamarm simulate ...``: the command line that runs exactly these settings."""
        ns = self.args(settings)
        out = ["pamarm", "simulate"]
        if ns.rig is not None:
            out += ["--rig", str(ns.rig)]
        if ns.controller is not None:
            out += ["--controller", ns.controller]
        for option in ("theta_alpha", "target", "stiffness", "load"):
            value = getattr(ns, option)
            if value is not None:
                out += ["--" + option.replace("_", "-"), _number(value)]
        for item in ns.set:
            out += ["--set", item]
        return out + list(extra)

    def command_text(self, settings: Settings, *extra: str) -> str:
        return shlex.join(self.command(settings, *extra))

    def rig_for(self, settings: Settings) -> Rig:
        """The rig these settings run: the CLI's own conversion applied to the rig loaded once.
        Raises the CLI's errors (:class:`pamarm.params.ParameterError`) for a setting it refuses."""
        changes = rig_changes(self.args(settings))
        return self.rig.replace(**changes) if changes else self.rig


def _number(v: float) -> str:
    """A float as the shortest text that reads back as the same float (``31`` for 31.0)."""
    v = float(v)
    if v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    return repr(v)
