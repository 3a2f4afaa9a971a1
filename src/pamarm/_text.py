"""User text at the boundary: strict numbers, and bounded, printable excerpts for messages.

Python's own ``int()`` and ``float()`` accept more than a user means by a number: ``1_0`` (10),
full-width or Arabic-Indic digits (``１０``), surrounding white space. A rig value, an option or a
CSV cell is a number only in the plain ASCII notation that TOML and every other tool reads the
same way, so that what pamarm accepts is what the user's other tools accept.

Messages quote what the user gave, but never more than :data:`EXCERPT_CHARS` characters of it,
and never a control character (an ANSI escape from a file must not recolour the terminal).
"""

from __future__ import annotations

import math
import re

#: At most this many characters of a user's value are quoted in a message.
EXCERPT_CHARS = 60

_INT = re.compile(r"[+-]?[0-9]+")
_FLOAT = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_SPECIAL = {"nan": math.nan, "+nan": math.nan, "-nan": math.nan, "inf": math.inf, "+inf": math.inf,
            "-inf": -math.inf, "infinity": math.inf, "+infinity": math.inf, "-infinity": -math.inf}
#: Integers typed in float notation (``1e3``) are exact only below 2**53.
EXACT_FLOAT_INT = 2**53


def parse_float(text: str) -> float:
    """``text`` as a float, in plain ASCII decimal notation (``-1.5e-3``, ``nan``, ``inf``);
    :class:`ValueError` for anything else (``1_0``, full-width digits, ``0x10``, empty)."""
    if _FLOAT.fullmatch(text):
        return float(text)
    special = _SPECIAL.get(text.lower()) if text.isascii() else None
    if special is None:
        raise ValueError(f"not a number: {excerpt(text)}")
    return special


def parse_int(text: str) -> int:
    """``text`` as an exact integer: ASCII digits with an optional sign, or an integral value in
    float notation below 2**53 (``1e3``); :class:`ValueError` otherwise."""
    if _INT.fullmatch(text):
        return int(text)
    v = parse_float(text)
    if not math.isfinite(v) or not v.is_integer() or abs(v) >= EXACT_FLOAT_INT:
        raise ValueError(f"not an integer: {excerpt(text)}")
    return int(v)


def is_plain_number(cell: str) -> bool:
    """Cheap check for the hot loop of a CSV reader: ASCII and no digit separators (what
    ``float()`` then accepts is exactly :func:`parse_float`'s notation, plus nan and inf)."""
    return cell.isascii() and "_" not in cell


def excerpt(value, limit: int = EXCERPT_CHARS) -> str:
    """``repr``-like quotation of ``value`` for a one-line message: control characters escaped,
    at most ``limit`` characters of it, with the total length said when it is cut."""
    if isinstance(value, str):
        if len(value) <= limit:
            return repr(value)
        return repr(value[:limit])[:-1] + f"...' ({len(value)} characters)"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return number_text(value)
    text = repr(value)
    if len(text) <= limit:
        return printable(text)
    return printable(text[:limit]) + f"... ({len(text)} characters)"


def printable(text: str, limit: int | None = None) -> str:
    """``text`` with every non-printable character escaped (``\\x1b``), optionally cut to ``limit``."""
    if limit is not None and len(text) > limit:
        text = text[: limit // 2] + "..." + text[-(limit - limit // 2):]
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def number_text(v) -> str:
    """A number for a message: integers exactly up to 20 digits (a 300-digit one is not quoted
    whole), floats with ``%g``."""
    if isinstance(v, int) and not isinstance(v, bool):
        s = str(v)
        return s if len(s) <= 20 else f"{s[:6]}... (a {len(s)}-digit integer)"
    return f"{v:g}"


def size_text(n: float) -> str:
    """Bytes as ``1.5 GiB``, ``300 MiB``, ``12 KiB``, ``17 bytes``."""
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            v = n / scale
            return f"{v:.3g} {unit}" if v < 1000 else f"{v:.0f} {unit}"
    return f"{int(n)} bytes"
