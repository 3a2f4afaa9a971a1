"""``pamarm explore``: the interactive explorer, a local page served by a Panel (Bokeh) server."""

from __future__ import annotations

import argparse
import sys

from pamarm.commands.common import add_report_options


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number 0-65535, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number 0-65535 (0: any free port), got {port}")
    return port


def add_parser(sub) -> None:
    p = sub.add_parser(
        "explore", help="interactive explorer in the browser: move a control, see the arm respond",
        description="Serve a local page where the brake law, its free parameter, the task and the calibrated "
                    "parameters are controls, and every change re-simulates the step response at once. "
                    "Needs the explore extra: pip install 'pamarm[explore]'.")
    p.add_argument("--rig", metavar="FILE", help="rig file (default: the built-in rig tomori2013)")
    p.add_argument("--port", type=_port, default=5006, metavar="PORT", help="port to serve on (default 5006; 0: any free port)")
    p.add_argument("--address", default="127.0.0.1", metavar="HOST",
                   help="address to bind (default 127.0.0.1: this computer only)")
    p.add_argument("--no-browser", action="store_true", help="do not open a browser; only print the address")
    add_report_options(p, "the address served ({\"url\", \"address\", \"port\"}) once the page is live")
    p.set_defaults(func=run)


def run(args) -> int:
    from pamarm.explore.server import serve

    def say(line: str) -> None:
        if not args.quiet:
            sys.stderr.write(line + "\n")
            sys.stderr.flush()

    return serve(args.rig, port=args.port, address=args.address, open_browser=not args.no_browser, say=say,
                 as_json=args.json)
