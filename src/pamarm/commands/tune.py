"""``pamarm tune``: optimise a brake law's free parameter over a scenario set, with its robustness."""

from __future__ import annotations

import json
import sys

from pamarm.commands.common import (add_cost_option, add_output_options, add_parallel_options, add_report_options,
                                   add_rig_options, command_line, integer, prepare, progress_for, rig_from_args)
from pamarm.study.writers import TUNE_FILES as FILES


def _weights(text: str):
    import argparse

    from pamarm._text import excerpt, parse_float

    try:
        w = tuple(parse_float(v.strip()) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers (J_v, J_e, settling), "
                                         f"got {excerpt(text)}") from None
    if len(w) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers (J_v, J_e, settling), "
                                         f"got {excerpt(text)}")
    return w


def add_parser(sub) -> None:
    from pamarm._laws import free_parameters, law_names

    tunable = tuple(k for k in law_names() if free_parameters(k))
    p = sub.add_parser(
        "tune", help="tune a brake law's free parameter over a scenario set",
        description="Optimise a brake law's free parameter (theta_alpha for the energy law) for a weighted objective "
                    "of brake-off-normalised J_v, J_e and settling time averaged over a scenario set (default: the "
                    "compare set), by a grid landscape refined with bounded Brent search (scipy.optimize), on all "
                    "local cores; report the optimum, the landscape and the spread of the per-scenario optima. "
                    "--target, --stiffness and --load change the rig's own case (the one --paper tunes).")
    add_rig_options(p, controller=None)
    p.add_argument("--controller", default="energy", choices=tunable, metavar="LAW",
                   help=f"brake law to tune: {', '.join(tunable)} (default: energy)")
    p.add_argument("--param", metavar="KEY[=LO:HI]",
                   help="the law's parameter to tune (default: its first free parameter), as a rig key in SI "
                        "(controller.dissipation_section=0.05:0.9) or with a unit (theta_alpha_deg=5:50); LO:HI "
                        "bound the search, in that key's unit (default: the parameter's documented range)")
    p.add_argument("--scenarios", metavar="FILE", help="TOML file of [[scenario]] tables (as for pamarm compare)")
    p.add_argument("--paper", action="store_true", help="tune on the rig's own case (the paper's) only")
    p.add_argument("--weights", type=_weights, default=(1.0, 1.0, 0.0), metavar="W_V,W_E,W_S",
                   help="weights of J_v/off, J_e/off and t_s/off (default 1,1,0)")
    p.add_argument("--points", type=integer(3, 10_000), default=17, metavar="N",
                   help="grid points of the landscape (default 17)")
    add_output_options(p, ", ".join(FILES))
    p.add_argument("--no-plot", action="store_true", help="with --out, skip landscape.png")
    add_parallel_options(p)
    add_report_options(p, "the result")
    add_cost_option(p)
    p.set_defaults(func=run)


def parse_param(text: str | None):
    """``KEY`` or ``KEY=LO:HI`` of ``--param`` as (KEY, (LO, HI) or None)."""
    from pamarm._text import excerpt, parse_float
    from pamarm.params import ParameterError

    if text is None:
        return None, None
    if "=" not in text:
        return text.strip(), None
    key, spec = (t.strip() for t in text.split("=", 1))
    parts = spec.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        lo, hi = (parse_float(v.strip()) for v in parts)
    except ValueError:
        raise ParameterError(f"--param {excerpt(text)}: expected KEY or KEY=LO:HI (the search's bounds in the "
                             f"key's unit)") from None
    return key, (lo, hi)


def run(args) -> int:
    import contextlib

    from pamarm import cost
    from pamarm._files import OutputFolder
    from pamarm.api import tune_parameter
    from pamarm.params import ParameterError
    from pamarm.study.scenarios import default_scenarios, load_scenarios

    law = args.controller
    args.controller = None  # the law tuned is the study's; the rig's own law is left alone
    rig = rig_from_args(args)
    if args.paper and args.scenarios:
        raise ParameterError("--paper and --scenarios exclude each other")
    if args.paper:
        scenarios = default_scenarios(rig)[:1]
    elif args.scenarios:
        scenarios = load_scenarios(args.scenarios)
    else:
        scenarios = None
    name, bounds = parse_param(args.param)
    key, lower, upper = tune_parameter(law, name, bounds, "--param", f"--param {args.param}")
    cost.check_rig(rig, allow_large=args.allow_large, what="each run of the tuning")
    command = command_line()
    # the folder is locked and checked before the search, and its files are replaced together at the end
    with OutputFolder(args.out, FILES, command=command, overwrite=args.overwrite) if args.out \
            else contextlib.nullcontext() as out:
        return _run(args, rig, law, key, scenarios, lower, upper, command, out)


def _run(args, rig, law, key, scenarios, lower, upper, command, out) -> int:
    from pamarm.study.writers import tune_document, write_tuning
    from pamarm.study import tune as T

    progress = progress_for(args, "tune")
    prepare(args, rig, progress)
    with progress:
        result = T.tune(rig, scenarios, law, key, weights=args.weights, points=args.points, lower=lower,
                        upper=upper, progress=progress, workers=args.workers, executor=args.executor)
    doc = tune_document(result, command)
    if out is not None:
        write_tuning(out, result, doc, plot=not args.no_plot)
    if args.json:
        sys.stdout.write(json.dumps(doc) + "\n")
    else:
        fp, s = result.parameter, result.spread()
        sys.stdout.write(
            f"{result.law} law, {fp.symbol} over {len(result.scenarios)} scenario(s), objective "
            f"{result.weights[0]:g} J_v/off + {result.weights[1]:g} J_e/off + {result.weights[2]:g} t_s/off:\n"
            f"  optimum {fp.symbol} = {fp.display(result.optimum):.4g} {fp.unit} (objective {result.optimum_objective:.4f}); "
            f"rig value {fp.display(result.default):.4g} {fp.unit} (objective {result.default_objective:.4f})\n"
            f"  per-scenario optima: median {s['median']:.4g}, mean {s['mean']:.4g} +- {s['std']:.3g}, "
            f"range [{s['min']:.4g}, {s['max']:.4g}] {fp.unit}; mean regret of the set optimum "
            f"{float(result.regret.mean()):.4f}, worst {float(result.regret.max()):.4f}\n"
            f"  {result.evaluations} runs\n")
    return 0
