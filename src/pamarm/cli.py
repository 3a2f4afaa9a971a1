"""Command-line interface: thin; it parses, loads, calls the library and writes.

Each sub-command lives in ``pamarm.commands.<name>`` with ``add_parser(subparsers)`` and
``run(args) -> int``. User errors end in exit status 2 and one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from pamarm import __version__
from pamarm.params import PamarmError

COMMANDS = ("simulate", "reproduce", "plot", "sweep", "bench", "compare", "tune", "run", "rig_emulator")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse prints usage too)
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pamarm", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"pamarm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f"pamarm.commands.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        from pamarm.commands.common import install_compile_notice

        install_compile_notice()
        return int(args.func(args) or 0)
    except PamarmError as exc:
        sys.stderr.write(f"pamarm: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("pamarm: interrupted\n")
        return 130
    except BrokenPipeError:
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
