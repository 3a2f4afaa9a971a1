"""``pamarm reproduce``: regenerate the paper's Figs 8-11, the theta_alpha sweep and a report."""

from __future__ import annotations

import sys

from pamarm.commands.common import (add_cost_option, add_input_limit_option, add_output_options, add_report_options,
                                   add_rig_options, command_line, input_limit, prepare, progress_for, rig_from_args)

#: full runs the study holds in memory at once (the kept cases of Figs 8-11)
RUNS_KEPT = 6


def add_parser(sub) -> None:
    p = sub.add_parser(
        "reproduce", help="reproduce the paper's study: Figs 8-11, sweep.csv, report.md and report.html",
        description="Run the paper's theta_alpha sweep (0-50 deg in 1 deg steps; 0 = no brake) on a rig, select "
                    "theta_alpha, check the paper's claims, measure the sensitivity to the calibrated parameters, "
                    "and write fig8.png, fig9.png, fig10.png, fig11.png, sweep.csv, sensitivity.csv, report.md, "
                    "report.html and config.toml.")
    add_rig_options(p, controller=None)
    add_output_options(p, "fig8-11.png, sweep.csv, sensitivity.csv, report.md, report.html and config.toml",
                       default="results")
    p.add_argument("--experiment", metavar="CSV",
                   help="a measured run to overlay in Fig 10 and compare in the report (format: docs/formats.md)")
    p.add_argument("--weights", metavar="W_V,W_E",
                   help="weights of J_v and J_e in the selection score, each normalised by its no-brake value "
                        "(default 0.75,0.25)")
    p.add_argument("--no-sensitivity", action="store_true", help="skip the sensitivity sweeps")
    add_report_options(p, "the selection, the verdicts and the files")
    add_input_limit_option(p)
    add_cost_option(p)
    p.set_defaults(func=run)


def _rig(args):
    """The rig of the options. The sweep sets theta_alpha itself, so when a changed task leaves the
    rig's own dissipation section out of range (e.g. ``--target 20`` with the rig's 30 deg), that
    section is shrunk to the largest allowed value instead of failing."""
    from pamarm.params import ParameterError

    try:
        return rig_from_args(args)
    except ParameterError as exc:
        if not str(exc).startswith("controller.dissipation_section"):
            raise
    args.set = [*args.set, "controller.dissipation_section=1e-6"]
    rig = rig_from_args(args)
    span = rig.task.target - rig.task.initial_angle
    original = rig_from_args(type(args)(rig=args.rig, set=[])).controller.dissipation_section
    return rig.replace(controller={"dissipation_section": min(original, span)})


def run(args) -> int:
    from pamarm import cost
    from pamarm.io.measured import load_measured_run
    from pamarm.study.reproduce import reproduce, selected_summary
    from pamarm.study.selection import SelectionError, parse_weights

    # every user input is checked before any work starts (the output folder at the start of reproduce())
    weights = parse_weights(args.weights)
    rig = _rig(args)
    cost.check_rig(rig, allow_large=args.allow_large, at_once=RUNS_KEPT, what="each run of the study")
    measured = load_measured_run(args.experiment, limit=input_limit(args)) if args.experiment else None

    bar = progress_for(args, "reproduce", unit="case")
    try:
        rep = reproduce(rig, args.out, weights=weights, measured=measured, sensitivity=not args.no_sensitivity,
                        rig_source=args.rig or "built-in rig tomori2013", command=command_line(),
                        progress=bar.message, overwrite=args.overwrite, before=lambda: prepare(args, rig, bar))
    except SelectionError as exc:  # the model failed (not the input): status 1, as a failed simulation
        bar.close()
        sys.stderr.write(f"pamarm: study failed: {exc}\n")
        return 1
    finally:
        bar.close()
    if args.json:
        import json

        s = rep.selection
        sys.stdout.write(json.dumps({
            "selected_theta_alpha_deg": s.theta_alpha_deg, "score": float(s.score[s.index]),
            "weights": [s.weights.speed, s.weights.area],
            "claims": [{"figure": c.figure, "statement": c.statement, "verdict": c.verdict, "evidence": c.evidence}
                       for c in rep.claims],
            "files": [str(f) for f in rep.files], "seconds": rep.seconds}) + "\n")
    else:
        sys.stdout.write(selected_summary(rep) + "\n")
    return 0
