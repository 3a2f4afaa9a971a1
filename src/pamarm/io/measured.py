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

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pamarm._files import CSV_FILE_LIMIT, read_text_file
from pamarm._text import printable
from pamarm.io.csvtable import read_numeric_table
from pamarm.params import PamarmError
from pamarm.sim import signals as S

#: CSV column name -> (internal signal name, factor from the CSV unit to SI)
KNOWN_COLUMNS: dict[str, tuple[str, float]] = {s[2]: (s[0], 1.0 / s[3]) for s in S.SIGNALS}
REQUIRED_COLUMNS = ("time_s", "theta_deg")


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
    #: the file's line number of each sample (None for a run not read from a file)
    lines: np.ndarray | None = None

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
                           dict(self.metadata), None if self.lines is None else self.lines[keep])


def _read_text(path: Path, limit: int) -> str:
    return read_text_file(path, printable(str(path), 200), "CSV file", MeasuredRunError, encoding="utf-8-sig",
                          limit=limit, limit_hint="--max-input-mb raises it")


def _known_list() -> str:
    return ", ".join(KNOWN_COLUMNS)


def load_measured_run(path: str | Path, *, limit: int = CSV_FILE_LIMIT,
                      required: tuple[str, ...] = REQUIRED_COLUMNS) -> MeasuredRun:
    """Read and validate a measured-run CSV (format in the module docstring and the README) of at
    most ``limit`` bytes; ``required``: the columns it must have (a replayed log needs the commands).

    Raises :class:`MeasuredRunError` with a one-line message naming the file, the line, the column
    and the value at fault.
    """
    p = Path(path)
    text = _read_text(p, limit)
    where = printable(str(p), 200)

    def check_header(header: list[str], lineno: int) -> None:
        for name in required:
            if name not in header:
                raise MeasuredRunError(f"{where}:{lineno}: the required column {name!r} is missing "
                                       f"(required: {', '.join(required)})")

    table = read_numeric_table(text, where, MeasuredRunError, KNOWN_COLUMNS, known_list=_known_list,
                               check_header=check_header,
                               header_hint=f"expected columns such as {', '.join(REQUIRED_COLUMNS)}")
    del text
    header, data = table.header, table.data
    time = table.column("time_s")
    bad = np.flatnonzero(np.diff(time) <= 0.0)
    if bad.size:
        i = int(bad[0]) + 1
        raise MeasuredRunError(f"{where}:{int(table.lines[i])}: column time_s: {cell_text(time[i])} s does not increase "
                               f"(previous sample {cell_text(time[i - 1])} s); time must be strictly increasing")
    if np.count_nonzero(time >= 0.0) < 2:
        raise MeasuredRunError(f"{where}: fewer than two samples at or after time 0 (the step command); "
                               f"time runs from {cell_text(time[0])} to {cell_text(time[-1])} s")
    columns = {}
    for j, name in enumerate(header):
        signal, factor = KNOWN_COLUMNS[name]
        columns[signal] = data[:, j] * factor
    return MeasuredRun(time=columns["time"], columns=columns, source=str(p), metadata=table.metadata,
                       lines=table.lines)


def cell_text(v: float) -> str:
    return f"{v:.10g}"
