"""Options shared by the commands that run a rig, and their conversion to rig overrides."""

from __future__ import annotations

import argparse
import math

from pamarm._text import excerpt, parse_float, parse_int
from pamarm.io.config import load_rig, parse_overrides
from pamarm.params import ParameterError, Rig

DEG = math.pi / 180.0


def _finite(text: str) -> float:
    try:
        v = parse_float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {excerpt(text)}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {excerpt(text)}")
    return v


finite_number = _finite


def integer(lo: int, hi: int):
    """An argparse type: an integer in [lo, hi], in plain digits (``1_0`` and full-width digits
    are refused, as they are in the rig file)."""

    def parse(text: str) -> int:
        try:
            v = parse_int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {excerpt(text)}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {excerpt(v)}")
        return v

    parse.__name__ = "integer"
    return parse


def add_input_limit_option(p: argparse.ArgumentParser) -> None:
    from pamarm._files import CSV_FILE_LIMIT

    p.add_argument("--max-input-mb", type=integer(1, 1_000_000), default=CSV_FILE_LIMIT // 2**20, metavar="MIB",
                   help=f"largest measured-run CSV to read, in MiB (default {CSV_FILE_LIMIT // 2**20})")


def input_limit(args) -> int:
    """The measured-run CSV size limit of ``--max-input-mb``, in bytes."""
    return args.max_input_mb * 2**20


def add_cost_option(p: argparse.ArgumentParser) -> None:
    from pamarm import cost

    p.add_argument(cost.ALLOW_FLAG, dest="allow_large", action="store_true",
                   help=f"run even when a run needs more than {cost.MAX_STEPS:.0e} integration steps or more than "
                        f"{cost.MAX_MEMORY_BYTES // 2**30} GiB (or half the machine's memory) for its signals")


def add_rig_options(p: argparse.ArgumentParser, *, controller: bool = True) -> None:
    p.add_argument("--rig", metavar="FILE", help="rig file, folder holding rig.toml, or a shipped rig's name (tomori2013, "
                                             "festo_dmsp20, mckibben_lab; default: tomori2013)")
    if controller:
        from pamarm.control.laws import LAW_IDS

        p.add_argument("--controller", choices=tuple(LAW_IDS), help="brake law (default: the rig's)")
        p.add_argument("--theta-alpha", type=_finite, metavar="DEG", help="dissipation section theta_alpha [deg]")
    p.add_argument("--target", type=_finite, metavar="DEG", help="desired angle [deg]")
    p.add_argument("--stiffness", type=_finite, metavar="NM_PER_DEG", help="joint stiffness [N m/deg]")
    p.add_argument("--load", type=_finite, metavar="N", help="load weight at the tip [N]")
    p.add_argument("--duration", type=_finite, metavar="S", help="simulated time [s]")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any rig parameter in SI units, e.g. brake.coil_time_constant=0.005 (repeatable)")


def rig_from_args(args) -> Rig:
    """Load the rig and apply the options: --set first, then the named options (in SI)."""
    changes = rig_changes(args)
    rig = load_rig(args.rig, None)
    return rig.replace(**changes) if changes else rig


def rig_changes(args) -> dict[str, dict]:
    """The changes the options make to the rig file's values, in SI: ``{section: {key: value}}``
    (for :meth:`Rig.replace`); ``pamarm explore`` applies them to the rig it loaded once."""
    changes = parse_overrides(args.set)
    named = {
        ("task", "target"): getattr(args, "target", None),
        ("task", "stiffness"): getattr(args, "stiffness", None),
        ("task", "load"): getattr(args, "load", None),
        ("sim", "duration"): getattr(args, "duration", None),
        ("controller", "dissipation_section"): getattr(args, "theta_alpha", None),
        ("controller", "law"): getattr(args, "controller", None),
    }
    scale = {("task", "target"): DEG, ("task", "stiffness"): 1.0 / DEG, ("controller", "dissipation_section"): DEG}
    for (section, key), value in named.items():
        if value is not None:
            changes.setdefault(section, {})[key] = value * scale.get((section, key), 1.0) if not isinstance(value, str) else value
    if getattr(args, "theta_alpha", None) is not None and args.theta_alpha <= 0:
        raise ParameterError(f"--theta-alpha {args.theta_alpha:g}: the dissipation section must be in (0, theta_d] deg")
    return changes
