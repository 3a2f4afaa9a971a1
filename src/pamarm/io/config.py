"""Strict loading and writing of rig files (TOML), and ``--set`` overrides."""

from __future__ import annotations

import hashlib
import tomllib
from importlib import resources
from pathlib import Path

import tomli_w

from pamarm._files import RIG_FILE_LIMIT, read_text_file
from pamarm._text import printable
from pamarm.units import DEG_PER_RAD
from pamarm.params import SECTIONS, ParameterError, PamarmError, Rig, coerce_override, rig_from_dict

BUILTIN_RIG = "tomori2013"


class ConfigFileError(PamarmError, ValueError):
    """A rig file cannot be read or is not valid TOML."""


def builtin_rigs() -> list[str]:
    """Names of the rigs shipped with the package (``rigs/<name>/rig.toml``)."""
    root = Path(str(resources.files("pamarm") / "rigs"))
    return sorted(d.name for d in root.iterdir() if (d / "rig.toml").is_file())


def builtin_rig_path(name: str = BUILTIN_RIG) -> Path:
    """Path of a rig shipped with the package (``rigs/<name>/rig.toml``)."""
    path = Path(str(resources.files("pamarm") / "rigs" / name / "rig.toml"))
    if not path.is_file():
        raise ConfigFileError(f"no built-in rig named {name!r}; built-in rigs: {', '.join(builtin_rigs())}")
    return path


def resolve_rig_path(path: str | Path | None) -> Path:
    """The rig file ``--rig`` means: a file, a folder holding ``rig.toml``, or the name of a
    built-in rig (``tomori2013``, ``festo_dmsp20``, ...); ``None`` is the default built-in rig.
    An existing path wins over a built-in name."""
    if path is None:
        return builtin_rig_path()
    p = Path(path)
    if p.is_dir() and (p / "rig.toml").is_file():
        return p / "rig.toml"
    if not p.exists() and str(path) in builtin_rigs():
        return builtin_rig_path(str(path))
    return p


def read_rig_text(path: str | Path | None) -> tuple[str, str]:
    """(text, source) of a rig file; ``None`` is the built-in rig (see :func:`resolve_rig_path`)."""
    p = resolve_rig_path(path)
    text = read_text_file(p, f"--rig {printable(str(p), 200)}", "rig.toml file", ConfigFileError, limit=RIG_FILE_LIMIT,
                          encoding="utf-8-sig")  # a byte-order mark, as some Windows editors write, is not TOML
    return text, str(p)


def parse_overrides(items: list[str] | None, label: str = "--set") -> dict[str, dict]:
    """``["brake.coil_time_constant=0.005", ...]`` to ``{"brake": {"coil_time_constant": 0.005}}``.

    A key may carry a unit suffix or be a task option's name (:mod:`pamarm._keys`): the value is
    converted to SI once, here; an SI angle only plausible in degrees is refused."""
    from pamarm._keys import check_plausible, resolve, to_si

    out: dict[str, dict] = {}
    for item in items or []:
        shown = printable(item, 120)
        if not item.isprintable():
            raise ParameterError(f"{label} {shown}: contains a control character (such as a newline); "
                                 f"expected section.key=value, e.g. sim.dt=5e-5")
        if "=" not in item:
            raise ParameterError(f"{label} {shown}: expected section.key=value, e.g. sim.dt=5e-5")
        name, text = item.split("=", 1)
        name, text = name.strip(), text.strip()
        if not text:
            raise ParameterError(f"{label} {shown}: the value is empty")
        if "." not in name and name not in _aliases():
            raise ParameterError(f"{label} {shown}: expected section.key=value, e.g. brake.coil_time_constant=0.005")
        key = resolve(name, f"{label} {name}")
        value = to_si(key, coerce_override(key.key, text))
        check_plausible(key, value, f"{label} {shown}")
        section, field_name = key.key.split(".", 1)
        out.setdefault(section, {})[field_name] = value
    return out


def _aliases():
    from pamarm._keys import ALIASES

    return ALIASES


def overrides_from_mapping(mapping, label: str = "overrides") -> dict[str, dict]:
    """SI overrides given as a mapping, to the nested form of :meth:`Rig.replace`: either nested
    (``{"brake": {"coil_time_constant": 0.005}}``) or flat with the keys of ``--set``
    (``{"brake.coil_time_constant": 0.005, "controller.dissipation_section_deg": 20}``)."""
    from pamarm._keys import resolve

    if mapping is None:
        return {}
    if not hasattr(mapping, "items"):
        raise ParameterError(f"{label}: expected a mapping of rig keys to values, e.g. "
                             f"{{'brake.coil_time_constant': 0.005}}, got {type(mapping).__name__}")
    out: dict[str, dict] = {}
    for name, value in mapping.items():
        if not isinstance(name, str):
            raise ParameterError(f"{label}: keys must be strings such as 'brake.coil_time_constant', got {name!r}")
        if isinstance(value, dict) and "." not in name:  # nested: a section's table
            for k, v in value.items():
                key = resolve(f"{name}.{k}", f"{label}[{name!r}][{k!r}]")
                out.setdefault(name, {})[key.key.split(".", 1)[1]] = _checked(key, v, label)
            continue
        key = resolve(name, f"{label}[{name!r}]")
        section, field_name = key.key.split(".", 1)
        out.setdefault(section, {})[field_name] = _checked(key, value, label)
    return out


def _checked(key, value, label):
    from pamarm._keys import check_plausible, to_si

    if isinstance(value, tuple):
        value = list(value)
    value = to_si(key, value)
    check_plausible(key, value, f"{label}[{key.name!r}]")
    return value


def _read_force_map(data: dict, source: str, base: Path | None) -> None:
    """Replace ``[muscle] force_map = "file.csv"`` by the map's columns (docs/muscles.md)."""
    muscle = data.get("muscle")
    if not isinstance(muscle, dict) or "force_map" not in muscle:
        return
    name = muscle.pop("force_map")
    if not isinstance(name, str) or not name.strip():
        raise ParameterError(f"muscle.force_map = {name!r}: expected the path of a force-map CSV file "
                             f"(relative to the rig file)")
    present = [k for k in ("map_pressure", "map_contraction", "map_force") if k in muscle]
    if present:
        raise ParameterError(f"muscle.force_map and muscle.{present[0]} are both given; give the map either as a "
                             f"CSV file (force_map) or as lists (map_pressure, map_contraction, map_force)")
    path = Path(name)
    if not path.is_absolute():
        if base is None:
            raise ParameterError(f"muscle.force_map = {name!r}: a relative path needs a rig file to be relative to "
                                 f"(rig read from {source})")
        path = base / path
    from pamarm.io.force_map import read_force_map

    muscle.update(read_force_map(path, f"muscle.force_map {path}"))


def rig_from_toml(text: str, source: str = "<string>", base: Path | None = None) -> Rig:
    """A rig from TOML text; ``base`` is the folder a relative ``muscle.force_map`` is read from."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigFileError(f"{printable(source, 200)}: not valid TOML ({printable(str(exc), 200)})") from None
    if not data:
        raise ConfigFileError(f"{printable(source, 200)}: the rig file is empty")
    _read_force_map(data, source, base)
    return rig_from_dict(data)


def load_rig(path: str | Path | None = None, overrides: list[str] | dict | None = None) -> Rig:
    """Load a rig file strictly and apply ``--set`` overrides (strings or a nested dict)."""
    text, source = read_rig_text(path)
    rig = rig_from_toml(text, source, Path(source).parent)
    if overrides:
        changes = parse_overrides(overrides) if isinstance(overrides, list) else overrides_from_mapping(overrides)
        rig = rig.replace(**changes)
    return rig


def rig_to_toml(rig: Rig) -> str:
    """The full resolved parameters as TOML, loadable again with :func:`load_rig`, with each key's
    unit and meaning as a comment (angles also in degrees), as in the shipped rig files."""
    import dataclasses

    data = rig.to_dict()
    lines = ["# A pamarm rig: every parameter in SI units (angles in rad). `pamarm params` lists each one's",
             "# unit, allowed range and meaning; the shipped rigs' README files give the source of every number."]
    for section, cls in SECTIONS.items():
        table = data[section]
        meta = {f.name: f.metadata for f in dataclasses.fields(cls)}
        lines += ["", f"[{section}]"]
        rows = [(f"{name} = {tomli_w.dumps({name: value}).split(' = ', 1)[1].strip()}", name, value)
                for name, value in table.items()]
        width = max((len(r[0]) for r in rows if len(r[0]) <= 48), default=0)
        for text, name, value in rows:
            m = meta[name]
            unit = m.get("unit", "")
            note = unit
            if unit == "rad" and isinstance(value, (int, float)) and not isinstance(value, bool):
                note = f"rad = {value * DEG_PER_RAD:.6g} deg"
            comment = f"{note}: {m['doc']}" if note else m["doc"]
            lines.append(f"{text.ljust(width)}  # {comment}" if len(text) <= 48 else f"{text}  # {comment}")
    return "\n".join(lines) + "\n"


def rig_hash(rig: Rig) -> str:
    """SHA-256 of the canonical TOML of a rig's values (provenance; comments are not part of it)."""
    return hashlib.sha256(tomli_w.dumps(rig.to_dict()).encode()).hexdigest()
