"""Options shared by the commands that run a rig, and their conversion to rig overrides."""

from __future__ import annotations

import argparse
import math

from pamarm._text import excerpt, parse_float, parse_int
from pamarm.io.config import load_rig, parse_overrides
from pamarm.params import ParameterError, Rig
from pamarm.units import RAD_PER_DEG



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
                   help=f"largest measured-run CSV to read [MiB] (default {CSV_FILE_LIMIT // 2**20})")


def input_limit(args) -> int:
    """The measured-run CSV size limit of ``--max-input-mb``, in bytes."""
    return args.max_input_mb * 2**20


def add_cost_option(p: argparse.ArgumentParser) -> None:
    from pamarm import cost

    p.add_argument(cost.ALLOW_FLAG, dest="allow_large", action="store_true",
                   help=f"run even when a run needs more than {cost.MAX_STEPS:.0e} integration steps or more than "
                        f"{cost.MAX_MEMORY_BYTES // 2**30} GiB (or half the machine's memory) for its signals")


def add_rig_file_option(p: argparse.ArgumentParser) -> None:
    from pamarm.io.config import builtin_rigs

    p.add_argument("--rig", metavar="FILE", help=f"rig file, folder holding rig.toml, or a shipped rig's name "
                                             f"({', '.join(builtin_rigs())}; default: tomori2013)")


def add_rig_options(p: argparse.ArgumentParser, *, controller: str | None = "one") -> None:
    """The rig and task options. ``controller``: ``"one"`` (``--controller LAW`` and
    ``--theta-alpha``), ``"list"`` (``--controller LAW[,LAW...]``, repeatable) or None."""
    from pamarm._laws import law_names
    from pamarm.control.registry import describe_laws

    add_rig_file_option(p)
    if controller == "one":
        p.add_argument("--controller", choices=law_names(), metavar="LAW",
                       help=f"brake law (default: the rig's): {describe_laws()}")
        p.add_argument("--theta-alpha", type=_finite, metavar="DEG",
                       help="dissipation section theta_alpha [deg] (laws with a section only)")
    elif controller == "list":
        p.add_argument("--controller", action="append", default=[], metavar="LAW[,LAW...]",
                       help=f"brake laws to run, comma-separated or repeated (default: all): {describe_laws()}")
    p.add_argument("--target", type=_finite, metavar="DEG", help="desired angle [deg]")
    p.add_argument("--stiffness", type=_finite, metavar="NM_PER_DEG", help="joint stiffness [N m/deg]")
    p.add_argument("--load", type=_finite, metavar="N", help="load weight at the tip [N]")
    p.add_argument("--duration", type=_finite, metavar="S", help="simulated time [s]")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any rig parameter in SI units, e.g. brake.coil_time_constant=0.005, or in the unit "
                        "a suffix names, e.g. controller.dissipation_section_deg=20 (repeatable)")


def add_output_options(p: argparse.ArgumentParser, files: str, *, default: str | None = None,
                       required: bool = False) -> None:
    """``--out DIR``, the folder a command writes its files into (the same in every command), and
    ``--overwrite``, without which an earlier output there is never replaced."""
    where = f" (default: {default})" if default else ""
    p.add_argument("--out", metavar="DIR", default=default, required=required,
                   help=f"folder to write {files} into{where}")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier output in --out")


def add_report_options(p: argparse.ArgumentParser, what: str = "the result") -> None:
    """``--json`` (machine-readable output on stdout) and ``--quiet`` (nothing on stderr but errors)."""
    p.add_argument("--json", action="store_true", help=f"print {what} as one JSON object on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress or notices on stderr (errors still)")


def add_parallel_options(p: argparse.ArgumentParser) -> None:
    """``--workers`` and ``--executor``: the local executors of sweeps, compare and tune."""
    p.add_argument("--workers", type=integer(1, 100_000), metavar="N",
                   help="local workers (default and at most: all usable cores)")
    p.add_argument("--executor", choices=("processes", "threads"), default="processes",
                   help="local workers are processes (default) or threads around the GIL-free kernel")


def laws_from_args(args) -> list[str] | None:
    """The laws of ``--controller LAW[,LAW...]`` (repeatable), or None (all)."""
    from pamarm._laws import law_names

    items = list(getattr(args, "controller", None) or [])
    if not items:
        return None
    laws = [t.strip() for item in items for t in item.split(",") if t.strip()]
    for law in laws:
        if law not in law_names():
            raise ParameterError(f"--controller {','.join(items)}: unknown brake law {law!r}; known: "
                                 f"{', '.join(law_names())}")
    if not laws:
        raise ParameterError(f"--controller {','.join(items)!r}: name at least one brake law; known: "
                             f"{', '.join(law_names())}")
    return laws


def rig_from_args(args, task_from=None) -> Rig:
    """Load the rig and apply the options: --set first, then the named options (in SI). An option
    the chosen law ignores (--theta-alpha with a law without a dissipation section) is an error.
    ``task_from``: a rig file whose task replaces the rig's before the options (a log's config.toml)."""
    from pamarm._laws import check_section_option

    changes = rig_changes(args)
    rig = load_rig(args.rig, None)
    if task_from is not None:
        rig = rig.replace(task=load_rig(task_from).task.to_dict())
    rig = rig.replace(**changes) if changes else rig
    theta_alpha = getattr(args, "theta_alpha", None)
    if theta_alpha is not None:
        check_section_option(rig.controller.law, rig, f"--theta-alpha {theta_alpha:g}")
    return rig


def rig_changes(args) -> dict[str, dict]:
    """The changes the options make to the rig file's values, in SI: ``{section: {key: value}}``
    (for :meth:`Rig.replace`); ``pamarm explore`` applies them to the rig it loaded once."""
    changes = parse_overrides(args.set)
    controller = getattr(args, "controller", None)
    named = {
        ("task", "target"): getattr(args, "target", None),
        ("task", "stiffness"): getattr(args, "stiffness", None),
        ("task", "load"): getattr(args, "load", None),
        ("sim", "duration"): getattr(args, "duration", None),
        ("controller", "dissipation_section"): getattr(args, "theta_alpha", None),
        ("controller", "law"): controller if isinstance(controller, str) else None,
    }
    scale = {("task", "target"): RAD_PER_DEG, ("task", "stiffness"): 1.0 / RAD_PER_DEG, ("controller", "dissipation_section"): RAD_PER_DEG}
    for (section, key), value in named.items():
        if value is not None:
            changes.setdefault(section, {})[key] = value * scale.get((section, key), 1.0) if not isinstance(value, str) else value
    theta_alpha = getattr(args, "theta_alpha", None)
    if theta_alpha is not None and theta_alpha <= 0:
        raise ParameterError(f"--theta-alpha {theta_alpha:g}: the dissipation section must be in (0, theta_d] deg")
    return changes


def progress_for(args, desc: str, unit: str = "run"):
    """The command's progress bar (nothing with ``--quiet``)."""
    from pamarm._progress import Progress

    return Progress(desc, quiet=getattr(args, "quiet", False), unit=unit)


def prepare(args, rig, progress=None, batch: bool = False) -> None:
    """Load or compile the kernel (``batch``: and the batch kernel of sweeps) before the work
    starts, saying so when it compiles."""
    from pamarm._progress import prepare_kernel

    prepare_kernel(rig, quiet=getattr(args, "quiet", False), say=progress.note if progress is not None else None,
                   batch=batch)


def command_line() -> list[str]:
    import sys

    return ["pamarm", *sys.argv[1:]]
