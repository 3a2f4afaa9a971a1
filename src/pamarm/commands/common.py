"""Options shared by the commands that run a rig, and their conversion to rig overrides."""

from __future__ import annotations

import argparse
import math

from pamarm.io.config import load_rig, parse_overrides
from pamarm.params import ParameterError, Rig
from pamarm.units import RAD_PER_DEG



def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return v


def add_rig_options(p: argparse.ArgumentParser, *, controller: bool = True) -> None:
    p.add_argument("--rig", metavar="FILE", help="rig file (default: the built-in rig tomori2013)")
    if controller:
        from pamarm.control.registry import LAW_NAMES, describe_laws

        p.add_argument("--controller", choices=tuple(LAW_NAMES), metavar="NAME",
                       help=f"brake law (default: the rig's): {describe_laws()}")
        p.add_argument("--theta-alpha", type=_finite, metavar="DEG", help="dissipation section theta_alpha [deg]")
    p.add_argument("--target", type=_finite, metavar="DEG", help="desired angle [deg]")
    p.add_argument("--stiffness", type=_finite, metavar="NM_PER_DEG", help="joint stiffness [N m/deg]")
    p.add_argument("--load", type=_finite, metavar="N", help="load weight at the tip [N]")
    p.add_argument("--duration", type=_finite, metavar="S", help="simulated time [s]")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any rig parameter in SI units, e.g. brake.coil_time_constant=0.005 (repeatable)")


def rig_from_args(args) -> Rig:
    """Load the rig and apply the options: --set first, then the named options (in SI)."""
    changes = parse_overrides(args.set)
    named = {
        ("task", "target"): getattr(args, "target", None),
        ("task", "stiffness"): getattr(args, "stiffness", None),
        ("task", "load"): getattr(args, "load", None),
        ("sim", "duration"): getattr(args, "duration", None),
        ("controller", "dissipation_section"): getattr(args, "theta_alpha", None),
        ("controller", "law"): getattr(args, "controller", None),
    }
    scale = {("task", "target"): RAD_PER_DEG, ("task", "stiffness"): 1.0 / RAD_PER_DEG, ("controller", "dissipation_section"): RAD_PER_DEG}
    for (section, key), value in named.items():
        if value is not None:
            changes.setdefault(section, {})[key] = value * scale.get((section, key), 1.0) if not isinstance(value, str) else value
    if getattr(args, "theta_alpha", None) is not None and args.theta_alpha <= 0:
        raise ParameterError(f"--theta-alpha {args.theta_alpha:g}: the dissipation section must be in (0, theta_d] deg")
    rig = load_rig(args.rig, None)
    return rig.replace(**changes) if changes else rig



def install_compile_notice() -> None:
    """Have the engine say on stderr, once, that it is compiling the simulation kernel when the
    disk cache does not hold it (the first run after an install or an upgrade), since that run
    takes several seconds longer than every later one. Only on a terminal: a pipe or a file gets
    the command's result and errors alone (one line for an error, as always)."""
    import sys

    if not sys.stderr.isatty():
        return
    from pamarm.sim import setup

    def notice() -> None:
        sys.stderr.write("pamarm: compiling the simulation kernel for this machine (the first run after an "
                         "install; about 10 s, then it is cached)\n")
        sys.stderr.flush()

    setup.compile_notice = notice
