"""``pamarm compare``: every brake law over a scenario set, normalised by brake-off runs."""

from __future__ import annotations

import json
import sys

from pamarm.commands.common import (add_cost_option, add_output_options, add_parallel_options, add_report_options,
                                   add_rig_options, command_line, laws_from_args, prepare, progress_for,
                                   rig_from_args)
from pamarm.study.writers import COMPARE_FILES as FILES


def add_parser(sub) -> None:
    p = sub.add_parser(
        "compare", help="compare the brake laws over a scenario set",
        description="Run every brake law (each over a sweep of its free parameter) on a scenario set (default: "
                    "the paper's case plus loads 0-15 N x targets 30-90 deg x stiffness 0.05-0.2 N m/deg) and "
                    "report each metric normalised by the brake-off run of the same scenario, with control cost, "
                    "on all local cores. --target, --stiffness and --load change the rig's own case, the first "
                    "scenario of the default set.")
    add_rig_options(p, controller="list")
    p.add_argument("--scenarios", metavar="FILE",
                   help="TOML file of [[scenario]] tables (name, load_n [N], target_deg [deg], "
                        "stiffness_nm_per_deg [N m/deg])")
    p.add_argument("--no-sweep", action="store_true", help="run each law at the rig's setting only")
    add_output_options(p, ", ".join(FILES))
    p.add_argument("--no-plot", action="store_true", help="with --out, skip the figures")
    add_parallel_options(p)
    add_report_options(p, "the summary")
    add_cost_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    import contextlib

    from pamarm import cost
    from pamarm._files import OutputFolder
    from pamarm.study.scenarios import load_scenarios

    laws = laws_from_args(args)
    args.controller = None  # the laws are the study's, not the rig's
    rig = rig_from_args(args)
    scenarios = load_scenarios(args.scenarios) if args.scenarios else None
    cost.check_rig(rig, allow_large=args.allow_large, what="each run of the comparison")
    command = command_line()
    # the folder is locked and checked before the study, and its files are replaced together at the end
    with OutputFolder(args.out, FILES, command=command, overwrite=args.overwrite) if args.out \
            else contextlib.nullcontext() as out:
        return _run(args, rig, laws, scenarios, command, out)


def _run(args, rig, laws, scenarios, command, out) -> int:
    from pamarm.study import compare as C
    from pamarm.study.tables import markdown_table
    from pamarm.study.writers import comparison_document, write_comparison

    progress = progress_for(args, "compare")
    prepare(args, rig, progress)
    with progress:
        result = C.compare(rig, scenarios, laws, sweep=not args.no_sweep, progress=progress, workers=args.workers,
                           executor=args.executor)
    document = comparison_document(rig, result, command)
    if out is not None:
        write_comparison(out, rig, result, document, plot=not args.no_plot)
    if args.json:
        sys.stdout.write(json.dumps(document) + "\n")
    else:
        sys.stdout.write(markdown_table(result) + "\n" + "\n".join(document["findings"]) + "\n")
    return 0
