"""Scenario sets for comparing and tuning brake laws: the rig's own case plus a documented grid, or
a TOML file of ``[[scenario]]`` tables (units at the boundary, as in the CLI options).

Scenario set (default): the rig's own case (the paper's) plus the grid of loads
``GRID_LOADS_N``, targets ``GRID_TARGETS_DEG`` and stiffnesses ``GRID_STIFFNESS_NM_PER_DEG``. The
dissipation section of a scenario is clipped to its span θd − θ0.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from pamarm.params import ParameterError, Rig
from pamarm.units import RAD_PER_DEG

GRID_LOADS_N = (0.0, 5.0, 10.0, 15.0)
GRID_TARGETS_DEG = (30.0, 60.0, 90.0)
GRID_STIFFNESS_NM_PER_DEG = (0.05, 0.1, 0.2)


@dataclass(frozen=True)
class Scenario:
    """One task: load weight [N], target angle [rad], joint stiffness [N m/rad]."""

    name: str
    load: float
    target: float
    stiffness: float

    def describe(self) -> dict:
        return {"scenario": self.name, "load_n": self.load, "target_deg": self.target / RAD_PER_DEG,
                "stiffness_nm_per_deg": self.stiffness * RAD_PER_DEG}


def default_scenarios(rig: Rig) -> list[Scenario]:
    """The rig's own case (named ``paper``) plus the documented grid."""
    out = [Scenario("paper", rig.task.load, rig.task.target, rig.task.stiffness)]
    for load in GRID_LOADS_N:
        for target in GRID_TARGETS_DEG:
            for stiffness in GRID_STIFFNESS_NM_PER_DEG:
                out.append(Scenario(f"L{load:g}N_T{target:g}deg_S{stiffness:g}", load, target * RAD_PER_DEG, stiffness / RAD_PER_DEG))
    return out


_SCENARIO_KEYS = {"name": str, "load_n": float, "target_deg": float, "stiffness_nm_per_deg": float}
_SCENARIO_NAME = re.compile(r"[\w .+=()-]{1,64}")


def load_scenarios(path: str | Path) -> list[Scenario]:
    """Read a scenario file: TOML with ``[[scenario]]`` tables of ``name``, ``load_n``,
    ``target_deg`` and ``stiffness_nm_per_deg`` (units at the boundary, as in the CLI options)."""
    from pamarm._files import read_text_file
    from pamarm._text import excerpt, printable

    p = Path(path)
    label = f"--scenarios {printable(str(p), 200)}"
    text = read_text_file(p, label, "TOML file of [[scenario]] tables", ParameterError, encoding="utf-8-sig")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{label}: not valid TOML ({exc})") from None
    entries = data.get("scenario")
    extra = sorted(set(data) - {"scenario"})
    if extra:
        raise ParameterError(f"{label}: unknown key {excerpt(extra[0])}; expected [[scenario]] tables")
    if not isinstance(entries, list) or not entries:
        raise ParameterError(f"{label}: expected at least one [[scenario]] table")
    out, names = [], set()
    for i, e in enumerate(entries):
        where = f"{label}: scenario {i + 1}"
        if not isinstance(e, dict):
            raise ParameterError(f"{where}: expected a table")
        unknown = sorted(set(e) - set(_SCENARIO_KEYS))
        if unknown:
            raise ParameterError(f"{where}: unknown key {excerpt(unknown[0])}; allowed: {', '.join(_SCENARIO_KEYS)}")
        missing = [k for k in _SCENARIO_KEYS if k not in e]
        if missing:
            raise ParameterError(f"{where}: missing key {missing[0]!r}")
        for k, typ in _SCENARIO_KEYS.items():
            v = e[k]
            if typ is float and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
                raise ParameterError(f"{where}: {k} = {excerpt(v)} must be a finite number")
            # the name goes into tables, figures and Markdown: plain words, no markup or terminal codes
            if typ is str and (not isinstance(v, str) or not _SCENARIO_NAME.fullmatch(v)):
                raise ParameterError(f"{where}: name = {excerpt(v)} must be 1 to 64 letters, digits, spaces or "
                                     f"._+-=()")
        if e["name"] in names:
            raise ParameterError(f"{where}: name {e['name']!r} is used twice")
        names.add(e["name"])
        out.append(Scenario(e["name"], float(e["load_n"]), float(e["target_deg"]) * RAD_PER_DEG,
                            float(e["stiffness_nm_per_deg"]) / RAD_PER_DEG))
    return out


def scenario_rig(rig: Rig, scenario: Scenario) -> Rig:
    """The rig with the scenario's task; the dissipation section is clipped to the span θd − θ0."""
    span = scenario.target - rig.task.initial_angle
    if span <= 0:
        raise ParameterError(f"scenario {scenario.name}: target {scenario.target / RAD_PER_DEG:g} deg must lie above the initial angle")
    section = min(rig.controller.dissipation_section, span)
    return rig.replace(task={"load": scenario.load, "target": scenario.target, "stiffness": scenario.stiffness},
                       controller={"dissipation_section": section})


def with_setting(rig: Rig, law: str, settings: dict[str, float]) -> Rig:
    """``rig`` with the law selected and its free parameters set (the section clipped to the span)."""
    changes = dict(settings)
    if "dissipation_section" in changes:
        changes["dissipation_section"] = min(changes["dissipation_section"], rig.task.target - rig.task.initial_angle)
    changes["law"] = law
    return rig.replace(controller=changes)


