"""``pamarm params``: every rig parameter with its unit, allowed range, value and source."""

from __future__ import annotations

import dataclasses
import fnmatch
import json
import re
import sys
from pathlib import Path

from pamarm.commands.common import add_report_options, add_rig_file_option

from pamarm.units import DEG_PER_RAD
#: A parameter row of a rig README: | `key` | value | unit | allowed | source | note |
_ROW = re.compile(r"^\|\s*`(?P<key>[a-z_]+\.[a-z_0-9]+)`\s*\|(?P<value>[^|]*)\|(?P<unit>[^|]*)\|(?P<allowed>[^|]*)\|"
                  r"(?P<source>[^|]*)\|(?P<note>.*)\|\s*$")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "params", help="list the rig parameters: unit, allowed range, value and source",
        description="List every rig parameter (or those KEY selects: a key such as brake.max_torque, a section such "
                    "as brake, a task option such as theta_alpha_deg, or a pattern such as '*time_constant') with its "
                    "SI unit, allowed range or choices, the rig's value (also in degrees for angles), its source "
                    "(from the README beside the rig file: paper, reconstruction, assumption, ...) and meaning.")
    p.add_argument("key", nargs="?", metavar="KEY", help="a key, a section, a task option or a pattern (default: all)")
    add_rig_file_option(p)
    add_report_options(p, "the parameters")
    p.set_defaults(func=run)


def sources(rig_file: Path) -> dict[str, dict[str, str]]:
    """Source and note of each key, from the README beside a rig file (empty without one)."""
    readme = rig_file.parent / "README.md"
    out: dict[str, dict[str, str]] = {}
    try:
        text = readme.read_text(encoding="utf-8") if readme.is_file() and readme.stat().st_size < 2**20 else ""
    except (OSError, UnicodeDecodeError):
        text = ""
    for line in text.splitlines():
        m = _ROW.match(line)
        if m:
            out[m.group("key")] = {"source": m.group("source").strip(), "note": m.group("note").strip()}
    return out


def rows(rig, origin: dict[str, dict[str, str]]) -> list[dict]:
    from pamarm.params import SECTIONS, _fmt_range

    data = rig.to_dict()
    out = []
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            key = f"{section}.{f.name}"
            m = f.metadata
            value = data[section].get(f.name)
            row = {"key": key, "unit": m.get("unit", ""),
                   "allowed": ", ".join(m["choices"]) if "choices" in m else _fmt_range(m),
                   "value": value, "source": origin.get(key, {}).get("source", ""), "doc": m.get("doc", "")}
            if m.get("unit") == "rad" and isinstance(value, (int, float)):
                row["value_deg"] = value * DEG_PER_RAD
            out.append(row)
    return out


def select(all_rows: list[dict], pattern: str | None) -> list[dict]:
    from pamarm._keys import ALIASES, resolve
    from pamarm.params import SECTIONS, ParameterError

    if pattern is None:
        return all_rows
    if pattern in SECTIONS:
        return [r for r in all_rows if r["key"].startswith(pattern + ".")]
    if any(c in pattern for c in "*?["):
        chosen = [r for r in all_rows if fnmatch.fnmatchcase(r["key"], pattern)]
        if not chosen:
            raise ParameterError(f"params {pattern}: no parameter matches; sections: {', '.join(SECTIONS)}")
        return chosen
    if pattern in ALIASES or "." in pattern:
        key = resolve(pattern, pattern).key
        return [r for r in all_rows if r["key"] == key]
    raise ParameterError(f"params {pattern}: not a key, a section ({', '.join(SECTIONS)}), a task option "
                         f"({', '.join(ALIASES)}) or a pattern such as '*.coil*'")


def _value_text(row: dict) -> str:
    v = row["value"]
    if v is None:
        return "-"
    if isinstance(v, list):
        return f"[{len(v)} values]"
    text = f"{v:g}" if isinstance(v, float) else str(v)
    if "value_deg" in row:
        text += f" ({row['value_deg']:.4g} deg)"
    return text


def run(args) -> int:
    from pamarm.io.config import load_rig, resolve_rig_path

    rig = load_rig(args.rig)
    chosen = select(rows(rig, sources(resolve_rig_path(args.rig))), args.key)
    if args.json:
        sys.stdout.write(json.dumps(chosen) + "\n")
        return 0
    table = [("key", "value", "unit", "allowed", "source", "meaning")]
    table += [(r["key"], _value_text(r), r["unit"], r["allowed"], r["source"] or "-", r["doc"]) for r in chosen]
    widths = [max(len(t[i]) for t in table) for i in range(5)]
    for t in table:
        sys.stdout.write("  ".join(c.ljust(w) for c, w in zip(t[:5], widths)) + "  " + t[5] + "\n")
    return 0
