"""Loading a measured run: a CSV of a step response recorded on a rig (or written by pamarm).

The format is the one of ``pamarm simulate --out``'s ``timeseries.csv``:

* lines starting with ``#`` are comments; a comment of the form ``# key: value`` (or
  ``# key = value``) is kept as metadata; blank lines are ignored;
* the first other line is the header: column names from :data:`pamarm.sim.signals.SIGNALS`
  (``time_s``, ``theta_deg``, ``p_flexor_kpa``, ...), in any order, each at most once;
  ``time_s`` and ``theta_deg`` are required, every other known column is optional, and an
  unknown column is an error that lists the known ones (a typo such as ``theta_rad`` must not be
  silently dropped);
* every following line has one value per column: finite decimal numbers in the column's unit
  (degrees, kPa, N, N m, V, J, s, as the suffix says);
* time is in seconds with **zero at the step command**, and strictly increasing; samples before
  the step (negative time) are allowed, and at least two samples must lie at or after zero.

Values are converted to SI once, here: ``run.columns["theta"]`` is in rad, ``run.columns["p_flexor"]``
in Pa.
"""

from __future__ import annotations

import csv
import math
import re
from array import array
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pamarm._files import CSV_FILE_LIMIT, read_text_file
from pamarm._text import excerpt, is_plain_number, printable
from pamarm.params import PamarmError
from pamarm.sim import signals as S

#: CSV column name -> (internal signal name, factor from the CSV unit to SI)
KNOWN_COLUMNS: dict[str, tuple[str, float]] = {s[2]: (s[0], 1.0 / s[3]) for s in S.SIGNALS}
REQUIRED_COLUMNS = ("time_s", "theta_deg")
_META = re.compile(r"^#\s*([A-Za-z0-9_.\- ]+?)\s*[:=]\s*(.*?)\s*$")


class MeasuredRunError(PamarmError, ValueError):
    """A measured-run CSV cannot be read or breaks the format (the message names line, column, value)."""


@dataclass(frozen=True, eq=False)
class MeasuredRun:
    """A measured step response: ``time`` [s] from the step command, ``columns`` of SI arrays keyed
    by signal name (``"theta"``, ``"p_flexor"``, ...; ``"time"`` included), ``source`` (the path),
    and ``metadata`` from ``# key: value`` comments."""

    time: np.ndarray
    columns: dict[str, np.ndarray]
    source: str
    metadata: dict[str, str] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"the measured run {self.source} has no signal {name!r}; "
                           f"it has: {', '.join(self.columns)}") from None

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def __len__(self) -> int:
        return len(self.time)

    def after_step(self) -> "MeasuredRun":
        """The samples at or after the step command (t >= 0)."""
        keep = self.time >= 0.0
        return MeasuredRun(self.time[keep], {k: v[keep] for k, v in self.columns.items()}, self.source,
                           dict(self.metadata))


def _read_text(path: Path, limit: int) -> str:
    return read_text_file(path, printable(str(path), 200), "CSV file", MeasuredRunError, encoding="utf-8-sig",
                          limit=limit, limit_hint="--max-input-mb raises it")


def _known_list() -> str:
    return ", ".join(KNOWN_COLUMNS)


def load_measured_run(path: str | Path, *, limit: int = CSV_FILE_LIMIT) -> MeasuredRun:
    """Read and validate a measured-run CSV (format in the module docstring and the README) of at
    most ``limit`` bytes.

    Raises :class:`MeasuredRunError` with a one-line message naming the file, the line, the column
    and the value at fault.
    """
    p = Path(path)
    text = _read_text(p, limit)
    where = printable(str(p), 200)
    metadata: dict[str, str] = {}
    header: list[str] | None = None
    header_line = 0
    values = array("d")  # row after row: 8 bytes a value, not a Python float each
    n_rows = 0
    t_prev = -math.inf
    lines = text.splitlines()
    del text
    for lineno, line in enumerate(lines, start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            m = _META.match(stripped)
            if m:
                metadata[m.group(1).strip()] = m.group(2)
            continue
        try:
            cells = [c.strip() for c in next(csv.reader([line]))]
        except csv.Error as exc:  # e.g. a field longer than the csv module's limit
            raise MeasuredRunError(f"{where}:{lineno}: not a valid CSV line ({exc})") from None
        if header is None:
            header, header_line = cells, lineno
            seen: set[str] = set()
            for name in header:
                if name == "":
                    raise MeasuredRunError(f"{where}:{lineno}: the header has an empty column name")
                if name not in KNOWN_COLUMNS:
                    raise MeasuredRunError(f"{where}:{lineno}: unknown column {excerpt(name)}; known columns: "
                                           f"{_known_list()}")
                if name in seen:
                    raise MeasuredRunError(f"{where}:{lineno}: column {name!r} appears twice in the header")
                seen.add(name)
            for name in REQUIRED_COLUMNS:
                if name not in seen:
                    raise MeasuredRunError(f"{where}:{lineno}: the required column {name!r} is missing "
                                           f"(required: {', '.join(REQUIRED_COLUMNS)})")
            time_col = header.index("time_s")
            continue
        if len(cells) != len(header):
            raise MeasuredRunError(f"{where}:{lineno}: expected {len(header)} values (one per header column), "
                                   f"got {len(cells)}")
        for name, cell in zip(header, cells):
            try:
                if not is_plain_number(cell):  # float() would read 1_0 and full-width digits
                    raise ValueError
                v = float(cell)
            except ValueError:
                raise MeasuredRunError(f"{where}:{lineno}: column {name}: {excerpt(cell)} is not a number") from None
            if not math.isfinite(v):
                raise MeasuredRunError(f"{where}:{lineno}: column {name}: {excerpt(cell)} is not finite")
            values.append(v)
        n_rows += 1
        t = values[-len(header) + time_col]
        if not t > t_prev:
            raise MeasuredRunError(f"{where}:{lineno}: column time_s: {cell_text(t)} s does not increase "
                                   f"(previous sample {cell_text(t_prev)} s); time must be strictly increasing")
        t_prev = t
    if header is None:
        raise MeasuredRunError(f"{where}: no header line (expected columns such as {', '.join(REQUIRED_COLUMNS)})")
    if not n_rows:
        raise MeasuredRunError(f"{where}:{header_line}: the header is not followed by any data")
    data = np.frombuffer(values, dtype=float).reshape(n_rows, len(header))
    time = data[:, header.index("time_s")]
    if np.count_nonzero(time >= 0.0) < 2:
        raise MeasuredRunError(f"{where}: fewer than two samples at or after time 0 (the step command); "
                               f"time runs from {cell_text(time[0])} to {cell_text(time[-1])} s")
    columns = {}
    for j, name in enumerate(header):
        signal, factor = KNOWN_COLUMNS[name]
        columns[signal] = data[:, j] * factor
    return MeasuredRun(time=columns["time"], columns=columns, source=str(p), metadata=metadata)


def cell_text(v: float) -> str:
    return f"{v:.10g}"
