"""Strict loading and writing of rig files (TOML), and ``--set`` overrides."""

from __future__ import annotations

import hashlib
import tomllib
from importlib import resources
from pathlib import Path

import tomli_w

from pamarm._files import RIG_FILE_LIMIT, read_text_file
from pamarm._text import printable
from pamarm.params import ParameterError, PamarmError, Rig, coerce_override, rig_from_dict

BUILTIN_RIG = "tomori2013"


class ConfigFileError(PamarmError, ValueError):
    """A rig file cannot be read or is not valid TOML."""


def builtin_rig_path(name: str = BUILTIN_RIG) -> Path:
    """Path of a rig shipped with the package (``rigs/<name>/rig.toml``)."""
    path = Path(str(resources.files("pamarm") / "rigs" / name / "rig.toml"))
    if not path.is_file():
        raise ConfigFileError(f"no built-in rig named {name!r}")
    return path


def read_rig_text(path: str | Path | None) -> tuple[str, str]:
    """(text, source) of a rig file; ``None`` is the built-in rig."""
    p = builtin_rig_path() if path is None else Path(path)
    text = read_text_file(p, f"--rig {printable(str(p), 200)}", "rig.toml file", ConfigFileError, limit=RIG_FILE_LIMIT,
                          encoding="utf-8-sig")  # a byte-order mark, as some Windows editors write, is not TOML
    return text, str(p)


def parse_overrides(items: list[str] | None) -> dict[str, dict]:
    """``["brake.coil_time_constant=0.005", ...]`` to ``{"brake": {"coil_time_constant": 0.005}}``."""
    out: dict[str, dict] = {}
    for item in items or []:
        shown = printable(item, 120)
        if not item.isprintable():
            raise ParameterError(f"--set {shown}: contains a control character (such as a newline); "
                                 f"expected section.key=value, e.g. sim.dt=5e-5")
        if "=" not in item:
            raise ParameterError(f"--set {shown}: expected section.key=value, e.g. sim.dt=5e-5")
        key, text = item.split("=", 1)
        key, text = key.strip(), text.strip()
        if not text:
            raise ParameterError(f"--set {shown}: the value is empty")
        value = coerce_override(key, text)
        section, name = key.split(".", 1)
        out.setdefault(section, {})[name] = value
    return out


def rig_from_toml(text: str, source: str = "<string>") -> Rig:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigFileError(f"{printable(source, 200)}: not valid TOML ({printable(str(exc), 200)})") from None
    if not data:
        raise ConfigFileError(f"{printable(source, 200)}: the rig file is empty")
    return rig_from_dict(data)


def load_rig(path: str | Path | None = None, overrides: list[str] | dict | None = None) -> Rig:
    """Load a rig file strictly and apply ``--set`` overrides (strings or a nested dict)."""
    text, source = read_rig_text(path)
    rig = rig_from_toml(text, source)
    if overrides:
        changes = parse_overrides(overrides) if isinstance(overrides, list) else overrides
        rig = rig.replace(**changes)
    return rig


def rig_to_toml(rig: Rig) -> str:
    """The full resolved parameters as TOML, loadable again with :func:`load_rig`."""
    return tomli_w.dumps(rig.to_dict())


def rig_hash(rig: Rig) -> str:
    """SHA-256 of the canonical TOML of a rig (provenance)."""
    return hashlib.sha256(rig_to_toml(rig).encode()).hexdigest()
