"""Command-line interface: thin; it parses, loads, calls the library and writes.

Each sub-command lives in ``pamarm.commands.<name>`` with ``add_parser(subparsers)`` and
``run(args) -> int``. User errors end in exit status 2 and one line on stderr, never a traceback.
Exit statuses: 0 done; 1 a run or study failed (a simulation stopped, the standard output could not
be written, out of memory); 2 bad input, or an output that cannot be written; 130 interrupted
(Ctrl-C); 143 terminated (SIGTERM, ``pamarm sweep``).
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import sys

from pamarm._version import __version__
from pamarm.errors import PamarmError, error_line, failure_line  # noqa: F401 (re-exported)

COMMANDS = ("simulate", "reproduce", "plot", "sweep", "bench", "compare", "tune", "run", "rig_emulator", "muscle",
            "params", "explore", "identify")
#: argparse quotes what was typed (``invalid choice: '...'``): at most this much of a message
MESSAGE_CHARS = 800


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage too)
        from pamarm._text import printable

        sys.stderr.write(f"{self.prog}: error: {printable(message, MESSAGE_CHARS)}\n")
        raise SystemExit(2)


class _ClosedStream:
    """Standard output when the process was started with it closed: writing is an error."""

    def write(self, text):
        raise OSError(errno.EBADF, "it is closed")

    def flush(self):
        pass


class _StdoutFailed(Exception):
    def __init__(self, error: OSError):
        super().__init__(str(error))
        self.error = error


class _Stdout:
    """``sys.stdout`` during a command: a failed write or flush (a full disk, a closed pipe) is
    told apart from a failed write of an output file."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        try:
            return self._stream.write(text)
        except OSError as exc:
            raise _StdoutFailed(exc) from None

    def flush(self):
        try:
            return self._stream.flush()
        except OSError as exc:
            raise _StdoutFailed(exc) from None

    def __getattr__(self, name):
        return getattr(self._stream, name)


#: what ``pamarm --help`` says of pamarm
DESCRIPTION = ("Simulate, study and run a one-joint arm lifted by antagonistic pneumatic artificial muscles, with a\n"
               "magnetorheological brake whose energy law damps its vibration (Tomori, Midorikawa & Nakamura, 2013).")
EPILOG = ("Start with 'pamarm reproduce --out results' (the paper's Figs 8-11 and a report) or 'pamarm simulate'.\n"
          "'pamarm COMMAND --help' tells each command's options; 'pamarm params' lists the rig's parameters.\n"
          "Exit status: 0 done, 1 a run or study failed, 2 bad input, 130 interrupted (Ctrl-C), 143 terminated.")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pamarm", description=DESCRIPTION, epilog=EPILOG,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"pamarm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"pamarm.commands.{name}").add_parser(sub)
    return parser


def _guard_standard_streams() -> None:
    """A closed descriptor 0, 1 or 2 is taken by /dev/null, so that no file pamarm opens later
    becomes the process's standard output by accident; a closed stdout is then an error to write."""
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
            if fd == 1:
                sys.stdout = _ClosedStream()
    if sys.stdout is None:
        sys.stdout = _ClosedStream()


def _stdout_failed(exc: OSError, stream) -> int:
    """Standard output cannot be written: one line, status 1, and no second complaint from the
    interpreter's own flush at exit."""
    try:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, stream.fileno())
        os.close(null)
    except (OSError, ValueError, AttributeError):
        pass
    if not isinstance(exc, BrokenPipeError):  # a reader that went away (| head) is not an error to report
        sys.stderr.write(f"pamarm: error: cannot write to standard output ({exc.strerror or exc})\n")
    return 1


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default: ``sys.argv[1:]``); returns the exit status."""
    return _main(argv, build_parser())


def _main(argv: list[str] | None, parser) -> int:
    argv = sys.argv[1:] if argv is None else argv
    _guard_standard_streams()
    stream = sys.stdout
    sys.stdout = _Stdout(stream)
    try:
        args = parser.parse_args(argv)
        code = int(args.func(args) or 0)
        sys.stdout.flush()
        return code
    except _StdoutFailed as exc:
        return _stdout_failed(exc.error, stream)
    except PamarmError as exc:
        sys.stderr.write(error_line(exc) + "\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("pamarm: interrupted\n")
        return 130
    except MemoryError:
        sys.stderr.write("pamarm: error: out of memory (shorten sim.duration, lengthen controller.sample_period, or "
                         "use fewer --workers)\n")
        return 1
    finally:
        if isinstance(sys.stdout, _Stdout):
            sys.stdout = stream


def entry() -> int:
    """The ``pamarm`` command (console script, ``python -m pamarm``): :func:`main`, with the
    garbage collector's objects frozen (:func:`gc.freeze`) twice (docs/performance.md):

    * once the parser is built, which imports numba and most of pamarm: what the imports made lives
      to the exit, and no full collection walks it again (one took 50-60 ms, at a sweep's pool
      start and again at its end);
    * once the command is done, for the interpreter's exit, which then collects none of them: its
      collection took numba's compiled code apart object by object, 0.3 s of every command that ran
      a kernel, after its output was written. Exit handlers still run.

    :func:`main` freezes nothing: a program (or a test) that calls it keeps its usual collection."""
    import gc

    parser = build_parser()
    gc.freeze()
    code = _main(None, parser)
    gc.freeze()
    return code


if __name__ == "__main__":
    raise SystemExit(entry())
