"""Atomic file output, the one way pamarm writes a file (used by every layer that writes)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from pamarm.errors import PamarmError


class OutputError(PamarmError, OSError):
    """An output directory or file cannot be written."""


_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_output(path: str | Path):
    """Write a file atomically: yields a temporary path in the same folder; when the block ends
    without an exception the file is flushed to disk and renamed over ``path``, otherwise it is
    removed. A crash therefore leaves either the old file or the new one, never half of one."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the file the usual permissions
        os.close(fd)
        yield Path(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError) and not isinstance(exc, PamarmError):  # a user's path: one clear line
            raise OutputError(f"{path}: cannot be written ({exc.strerror or exc})") from None
        raise


def read_text_file(path: Path, label: str, kind: str, error: type[Exception], encoding: str = "utf-8") -> str:
    """The text of a user's file, or ``error`` with one line naming ``label`` (e.g. ``--rig FILE``)
    and what is wrong: missing, a directory, unreadable, not UTF-8 text, or binary (NUL bytes)."""
    try:
        raw = Path(path).read_bytes()
    except IsADirectoryError:
        raise error(f"{label}: is a directory, expected a {kind}") from None
    except FileNotFoundError:
        raise error(f"{label}: no such file") from None
    except OSError as exc:
        raise error(f"{label}: cannot be read ({exc.strerror})") from None
    try:
        text = raw.decode(encoding)
    except UnicodeDecodeError as exc:
        raise error(f"{label}: not a text file (not valid UTF-8 at byte {exc.start})") from None
    if "\x00" in text:
        raise error(f"{label}: not a text file (contains NUL bytes)")
    return text
