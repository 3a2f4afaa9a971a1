"""``pamarm rig-emulator``: the simulated rig behind the serial protocol, on a pseudo-terminal.

The plant is compiled (or loaded from numba's cache) before the port is printed: once the port is
on stdout the emulator answers a HELLO at once. Exit status: 0 every connection was served, 1 no
host said HELLO within ``--wait``, 2 bad input.
"""

from __future__ import annotations

import sys

from pamarm.commands.common import add_rig_options


def add_parser(sub) -> None:
    p = sub.add_parser(
        "rig-emulator", help="emulate the rig's microcontroller on a pseudo-terminal",
        description="Open a pseudo-terminal pair, print the port to connect to (first line on stdout), and serve "
                    "the pamarm serial protocol with the simulated plant in real time, as the rig's firmware "
                    "would. Connect with: pamarm run --backend serial:PORT")
    add_rig_options(p, controller=None)
    from pamarm.commands.run import _finite

    p.add_argument("--rate", type=_finite, metavar="HZ", help="sample rate [Hz] (default: 1/controller.sample_period)")
    p.add_argument("--settle", type=_finite, default=0.0, metavar="S",
                   help="the host's --settle [s] (the emulator's clock of fault times starts at the step)")
    p.add_argument("--fault", metavar="KIND@S[:VALUE]",
                   help="inject a fault S seconds after the step: dropout, nan, frozen, stale, crc, delay, range, exit")
    p.add_argument("--lockstep", action="store_true",
                   help="wait for each command before stepping (the rig's clock slips instead of commands arriving "
                        "late): reproduces pamarm simulate exactly on a loaded machine")
    p.add_argument("--realtime", action="store_true",
                   help="request real-time (SCHED_FIFO) scheduling (Linux, needs CAP_SYS_NICE); if refused, say so")
    p.add_argument("--connections", type=int, default=1, metavar="N", help="serve N connections, then exit (default 1)")
    p.add_argument("--wait", type=_positive, default=60.0, metavar="S",
                   help="give up if no host says HELLO within this time [s] (default 60)")
    p.add_argument("--json", action="store_true",
                   help='print the port as {"port": ...} and, at the end, the connections as one JSON object on stdout')
    p.add_argument("--quiet", action="store_true", help="no line per connection or warnings on stderr (errors still)")
    p.set_defaults(func=run, controller=None, theta_alpha=None)


def _positive(text: str) -> float:
    import argparse
    import math

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds > 0, got {text!r}")
    return v


def run(args) -> int:
    import os
    import tty

    from pamarm.commands.run import SLOW_START_NOTICE, SlowStart, rig_for_run
    from pamarm.runtime.text import untrusted
    from pamarm.params import ParameterError
    from pamarm.runtime.plant import Fault, FdLink, RealtimePlant

    rig = rig_for_run(args, host=False)  # the command timeout comes from the host's HELLO
    if args.connections < 1:
        raise ParameterError(f"--connections {args.connections}: must be at least 1")
    fault = Fault.parse(args.fault) if args.fault else None
    if args.realtime:
        from pamarm.runtime.loop import request_realtime

        refused = request_realtime()
        if refused and not args.quiet:
            sys.stderr.write(f"pamarm rig-emulator: warning: {refused}; running without it\n")
    # compile (or load) the plant first: the port is printed only when the rig can answer at once
    with SlowStart("compiling the simulated rig (the first run after an install compiles it, 10-30 s; later runs "
                   "load it from the cache)", prog="pamarm rig-emulator", after=None if args.quiet else SLOW_START_NOTICE):
        plant = RealtimePlant(rig, None, fault=fault, lockstep=args.lockstep)
    master, slave = os.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    port = os.ttyname(slave)
    import json

    sys.stdout.write((json.dumps({"port": port}) if args.json else port) + "\n")
    sys.stdout.flush()
    plant.link = FdLink(master)
    ended = []
    try:
        for i in range(args.connections):
            why = plant.serve(hello_timeout=args.wait, pre_step=args.settle)
            safe = plant.describe_safe_state()
            ended.append({"ended": why, "safe_state": plant.safe_entered, "safe_outputs": safe or None,
                          "late_commands": plant.late_commands, "skipped_samples": plant.skipped_ticks})
            if not args.quiet:
                sys.stderr.write(f"pamarm rig-emulator: connection {i + 1} ended: {untrusted(why)}"
                                 f"{f'; the rig is in its safe state ({safe})' if safe else ''}; "
                                 f"{plant.late_commands} late commands, {plant.skipped_ticks} skipped samples\n")
            plant.safe_entered = None
            plant.late_commands = 0
            plant.skipped_ticks = 0
            if why.startswith("no HELLO"):
                return 1
    finally:
        os.close(master)
        os.close(slave)
        if args.json:
            sys.stdout.write(json.dumps({"port": port, "connections": ended}) + "\n")
    return 0
