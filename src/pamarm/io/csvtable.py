"""The one reader of the numeric CSV files users give pamarm (measured runs, force maps, bench data).

Every such file has the same grammar: lines starting with ``#`` are comments (a comment of the form
``# key: value`` or ``# key = value`` is kept as metadata), blank lines are ignored, the first other
line is a header of known column names, each at most once, and every following line holds one
finite number per column in plain ASCII notation (``1_0`` and full-width digits are refused, as in
:mod:`pamarm._text`). Errors are one line naming the file, the line, the column and the value.
"""

from __future__ import annotations

import csv
import math
import re
from array import array
from dataclasses import dataclass, field
from typing import Callable, Collection

import numpy as np

from pamarm._text import excerpt, is_plain_number

_META = re.compile(r"^#\s*([A-Za-z0-9_.\- ]+?)\s*[:=]\s*(.*?)\s*$")


@dataclass(frozen=True)
class NumericTable:
    """A parsed CSV: ``header`` (column names in file order), ``data`` (rows × columns, the file's
    units), ``lines`` (the file's line number of each row), ``header_line`` and ``metadata``."""

    header: list[str]
    data: np.ndarray
    lines: np.ndarray
    header_line: int
    metadata: dict[str, str] = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.header.index(name)]


def read_numeric_table(text: str, where: str, error: type[Exception], known: Collection[str], *,
                       known_list: Callable[[], str] | None = None,
                       check_header: Callable[[list[str], int], None] | None = None,
                       header_hint: str = "", max_rows: int | None = None, what: str = "data") -> NumericTable:
    """Parse ``text`` (from the file ``where``) into a :class:`NumericTable`, raising ``error`` with
    one line on the first fault. ``known`` are the allowed column names (``known_list()`` says them
    in the message for an unknown one); ``check_header(header, line)`` may refuse a header that is
    well formed but incomplete; ``header_hint`` says what a header looks like when there is none;
    at most ``max_rows`` rows (``what``, in the messages) are read."""
    metadata: dict[str, str] = {}
    header: list[str] | None = None
    header_line = 0
    values = array("d")  # row after row: 8 bytes a value, not a Python float each
    row_lines = array("q")
    lines = text.splitlines()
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
            raise error(f"{where}:{lineno}: not a valid CSV line ({exc})") from None
        if header is None:
            header, header_line = cells, lineno
            seen: set[str] = set()
            for name in header:
                if name == "":
                    raise error(f"{where}:{lineno}: the header has an empty column name")
                if name not in known:
                    listed = known_list() if known_list else ", ".join(known)
                    raise error(f"{where}:{lineno}: unknown column {excerpt(name)}; known columns: {listed}")
                if name in seen:
                    raise error(f"{where}:{lineno}: column {name!r} appears twice in the header")
                seen.add(name)
            if check_header is not None:
                check_header(header, lineno)
            continue
        if len(cells) != len(header):
            raise error(f"{where}:{lineno}: expected {len(header)} values (one per header column), got {len(cells)}")
        for name, cell in zip(header, cells):
            try:
                if not is_plain_number(cell):  # float() would read 1_0 and full-width digits
                    raise ValueError
                v = float(cell)
            except ValueError:
                raise error(f"{where}:{lineno}: column {name}: {excerpt(cell)} is not a number") from None
            if not math.isfinite(v):
                raise error(f"{where}:{lineno}: column {name}: {excerpt(cell)} is not finite")
            values.append(v)
        row_lines.append(lineno)
        if max_rows is not None and len(row_lines) > max_rows:
            raise error(f"{where}: more than {max_rows} {what}")
    if header is None:
        raise error(f"{where}: no header line" + (f" ({header_hint})" if header_hint else ""))
    if not row_lines:
        raise error(f"{where}:{header_line}: the header is not followed by any {what}")
    data = np.frombuffer(values, dtype=float).reshape(len(row_lines), len(header))
    return NumericTable(header=header, data=data, lines=np.frombuffer(row_lines, dtype=np.int64),
                        header_line=header_line, metadata=metadata)
