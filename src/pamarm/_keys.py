"""Rig keys as users type them: ``section.key`` in SI, the same key with a unit suffix
(``controller.dissipation_section_deg``), or a task option's name (``theta_alpha_deg``).

Every place a user names a rig parameter (``--set``, sweep axes, ``tune --param``, the Python
API's ``overrides`` and sweep axes) resolves the name here, once, into the SI key and the factor
that converts the typed value to SI. A value for an SI angle key that is only plausible in
degrees is refused here too, with a message that says so.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass

from pamarm._text import number_text, printable
from pamarm.params import SECTIONS, ParameterError, field_metadata
from pamarm.units import RAD_PER_DEG


#: The task options of the command line and the Python API, as rig keys with their typed unit:
#: name -> (SI key, factor from the typed unit to SI, typed unit).
ALIASES: dict[str, tuple[str, float, str]] = {
    "theta_alpha_deg": ("controller.dissipation_section", RAD_PER_DEG, "deg"),
    "target_deg": ("task.target", RAD_PER_DEG, "deg"),
    "stiffness_nm_per_deg": ("task.stiffness", 1.0 / RAD_PER_DEG, "N m/deg"),
    "load_n": ("task.load", 1.0, "N"),
    "duration_s": ("sim.duration", 1.0, "s"),
}

#: Unit suffixes a ``section.key`` may carry: suffix -> (SI unit of the key, factor to SI, unit).
SUFFIXES: dict[str, tuple[str, float, str]] = {
    "nm_per_deg": ("N m/rad", 1.0 / RAD_PER_DEG, "N m/deg"),
    "deg": ("rad", RAD_PER_DEG, "deg"),
    "kpa": ("Pa", 1e3, "kPa"),
    "ms": ("s", 1e-3, "ms"),
}

#: An SI angle [rad] beyond this magnitude is taken for degrees typed by mistake.
PLAUSIBLE_RAD = 2.0 * math.pi


@dataclass(frozen=True)
class Key:
    """A resolved name: ``key`` (``section.key``, SI), ``scale`` (typed value x scale = SI value),
    ``unit`` (the typed unit) and ``si_unit`` (the key's unit)."""

    name: str
    key: str
    scale: float
    unit: str
    si_unit: str

    @property
    def meta(self) -> dict:
        return field_metadata(self.key)

    @property
    def in_si(self) -> bool:
        return self.scale == 1.0 and self.unit == self.si_unit

    def column(self) -> str:
        """The name of this key's column in a table: the name as typed if it carries a unit,
        else the SI key with its unit as a suffix (``task.load_n``; none for dimensionless keys)."""
        if self.name != self.key:
            return self.name
        return self.key + (f"_{unit_suffix(self.si_unit)}" if self.si_unit else "")


def unit_suffix(unit: str) -> str:
    """``"N m/rad"`` -> ``"nm_per_rad"``, ``"m^3/(s Pa)"`` -> ``"m3_per_s_pa"``: a unit as a name suffix."""
    text = unit.replace("N m", "Nm").replace("^", "").replace("(", "").replace(")", "")
    text = text.replace("/", " per ")
    return re.sub(r"\s+", "_", text.strip()).lower()


def _field_unit(key: str) -> str | None:
    section, _, name = key.partition(".")
    cls = SECTIONS.get(section)
    if cls is None:
        return None
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f.metadata.get("unit", "")
    return None


def resolve(name: str, label: str | None = None) -> Key:
    """The :class:`Key` a typed name means; a :class:`ParameterError` naming ``label`` (default:
    the name) and what is known if there is none."""
    name = name.strip()
    label = printable(name if label is None else label, 120)
    if name in ALIASES:
        key, scale, unit = ALIASES[name]
        return Key(name, key, scale, unit, _field_unit(key) or "")
    if "." in name:
        unit = _field_unit(name)
        if unit is not None:
            return Key(name, name, 1.0, unit, unit)
        for suffix, (si_unit, scale, shown) in SUFFIXES.items():
            if name.endswith("_" + suffix):
                base = name[: -len(suffix) - 1]
                if _field_unit(base) == si_unit:
                    return Key(name, base, scale, shown, si_unit)
    elif name:
        raise ParameterError(f"{label}: expected section.key (SI, e.g. brake.coil_time_constant), the key with a unit "
                             f"suffix (controller.dissipation_section_deg) or one of {', '.join(ALIASES)}")
    field_metadata(name, label)  # raises, naming the known sections or keys
    raise AssertionError(name)  # pragma: no cover


def check_plausible(key: Key, value, label: str) -> None:
    """Refuse an SI angle that is only plausible in degrees (``controller.dissipation_section=30``)."""
    if not key.in_si or key.si_unit != "rad" or isinstance(value, (str, bool)):
        return
    values = value if isinstance(value, (list, tuple)) else [value]
    for v in values:
        if isinstance(v, (int, float)) and math.isfinite(v) and abs(v) > PLAUSIBLE_RAD:
            raise ParameterError(
                f"{label}: {key.key} = {number_text(v)} rad is {number_text(v / RAD_PER_DEG)} deg, not a plausible angle; "
                f"{key.key} is in radians (SI). If you meant {number_text(v)} deg, write {key.key}_deg="
                f"{number_text(v)} (or {key.key}={v * RAD_PER_DEG:.6g})")


def to_si(key: Key, value):
    """A typed value (number, or list of numbers for a table key) in SI."""
    if key.scale == 1.0 or isinstance(value, (str, bool)):
        return value
    if isinstance(value, (list, tuple)):
        return [v * key.scale for v in value]
    return value * key.scale
