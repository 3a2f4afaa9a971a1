"""Text from outside (a rig's messages, paths, options) made safe for a log, a summary or a terminal.

Whatever a rig sends is untrusted: an ERROR frame's text may hold newlines (which would forge
``# key: value`` metadata lines in ``run.csv`` or break its rows), ANSI escape sequences (which
repaint a terminal), NUL bytes (which make a log unreadable as text) or Unicode line separators.
:func:`untrusted` turns any such text into one printable line: every character that
:meth:`str.isprintable` rejects (control characters, line and paragraph separators, format
characters such as bidirectional overrides, unassigned code points) is written as a Python-style
escape (``\\n``, ``\\x1b``, ``\\u2028``), and the result is cut to a bounded length.
"""

from __future__ import annotations

#: longest excerpt of outside text quoted in a message [characters, after escaping]
MAX_TEXT = 200

_NAMED = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _escape(ch: str) -> str:
    if ch in _NAMED:
        return _NAMED[ch]
    code = ord(ch)
    if code < 0x100:
        return f"\\x{code:02x}"
    if code < 0x10000:
        return f"\\u{code:04x}"
    return f"\\U{code:08x}"


def untrusted(text: str | bytes, limit: int = MAX_TEXT) -> str:
    """``text`` (bytes are decoded as UTF-8, invalid bytes replaced) as one printable line of at
    most ``limit`` characters (plus an ellipsis when cut); nothing in it can start a new line or
    drive a terminal."""
    if isinstance(text, (bytes, bytearray)):
        text = bytes(text).decode("utf-8", errors="replace")
    out = []
    n = 0
    for ch in str(text):
        piece = ch if ch == " " or ch.isprintable() else _escape(ch)
        if n + len(piece) > limit:
            out.append("...")
            break
        out.append(piece)
        n += len(piece)
    return "".join(out)
