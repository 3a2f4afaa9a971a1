"""Reading and writing a muscle's force map: the CSV of the ``table`` muscle model (docs/muscles.md).

The format:

* lines starting with ``#`` are comments, blank lines are ignored;
* the first other line is the header, three columns in any order: the gauge pressure, as
  ``pressure_kpa``, ``pressure_bar``, ``pressure_mpa`` or ``pressure_pa``; the contraction, as
  ``contraction`` (a ratio, 0.1 = 10 %) or ``contraction_pct`` (per cent); and ``force_n``;
* every following line is one point of the map: finite numbers in the header's units. The points
  of one pressure form that pressure's curve; they may come in any order.

A rig file names the map with ``[muscle] force_map = "map.csv"`` (a path relative to the rig file);
the loader reads it into ``muscle.map_pressure``, ``muscle.map_contraction`` and
``muscle.map_force`` (SI), so the resolved rig (``config.toml`` of a run) carries the data itself.
"""

from __future__ import annotations

from pathlib import Path

from pamarm._files import atomic_output, read_text_file
from pamarm.io.csvtable import read_numeric_table
from pamarm.params import PamarmError

#: header name -> (quantity, factor to SI)
COLUMNS = {
    "pressure_pa": ("pressure", 1.0),
    "pressure_kpa": ("pressure", 1e3),
    "pressure_bar": ("pressure", 1e5),
    "pressure_mpa": ("pressure", 1e6),
    "contraction": ("contraction", 1.0),
    "contraction_pct": ("contraction", 1e-2),
    "force_n": ("force", 1.0),
}
QUANTITIES = ("pressure", "contraction", "force")
#: the most points a map may have (a map is a few curves of tens of points; this bounds the work)
MAX_POINTS = 100_000


class ForceMapError(PamarmError, ValueError):
    """A force-map CSV cannot be read or breaks the format (the message names line, column, value)."""


def read_force_map(path: str | Path, label: str | None = None) -> dict[str, list[float]]:
    """The map as ``{"map_pressure": [...], "map_contraction": [...], "map_force": [...]}`` in SI.

    Raises :class:`ForceMapError` with one line naming the file, the line, the column and the value."""
    p = Path(path)
    where = label or str(p)
    text = read_text_file(p, where, "force-map CSV file", ForceMapError, encoding="utf-8-sig")

    def check_header(header: list[str], lineno: int) -> None:
        seen: dict[str, str] = {}
        for name in header:
            quantity = COLUMNS[name][0]
            if quantity in seen:
                raise ForceMapError(f"{where}:{lineno}: columns {seen[quantity]!r} and {name!r} both give the {quantity}")
            seen[quantity] = name
        missing = [q for q in QUANTITIES if q not in seen]
        if missing:
            raise ForceMapError(f"{where}:{lineno}: the header has no {missing[0]} column (expected e.g. "
                                f"pressure_kpa,contraction,force_n)")

    table = read_numeric_table(text, where, ForceMapError, COLUMNS, check_header=check_header,
                               header_hint="expected pressure_kpa,contraction,force_n", max_rows=MAX_POINTS,
                               what="points")
    out: dict[str, list[float]] = {}
    for j, name in enumerate(table.header):
        quantity, factor = COLUMNS[name]
        out[quantity] = (table.data[:, j] * factor).tolist()
    return {"map_pressure": out["pressure"], "map_contraction": out["contraction"], "map_force": out["force"]}


def write_force_map(path: str | Path, pressure, contraction, force, comment: str = "") -> None:
    """Write a map (SI columns) in the CSV format above: ``pressure_kpa,contraction,force_n``,
    every value to full precision (atomically)."""
    lines = [f"# {c}" for c in comment.splitlines()] if comment else []
    lines.append("pressure_kpa,contraction,force_n")
    lines += [f"{p / 1e3!r},{e!r},{f!r}" for p, e, f in zip(pressure, contraction, force)]
    with atomic_output(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
