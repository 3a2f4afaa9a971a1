"""``pamarm identify``: fit the rig's parameters to its logs (docs/identify.md)."""

from __future__ import annotations

import json
import sys

from pamarm.commands.common import (add_input_limit_option, add_output_options, add_report_options,
                                    add_rig_file_option, input_limit, integer)


def add_parser(sub) -> None:
    from pamarm.study.identify import DEFAULT_KEYS, NOISE_CHANNELS

    p = sub.add_parser(
        "identify", help="fit the rig's parameters to logs of the rig",
        description="Fit rig parameters to logs of a rig by output error: every LOG's recorded commands are replayed "
                    "and the measured angle, pressures and forces compared, each weighted by its noise level. "
                    "Writes the fitted rig.toml, identify.json and report.md/report.html into --out.")
    p.add_argument("logs", nargs="*", metavar="LOG",
                   help="a pamarm run --out or simulate --out folder (run.csv or timeseries.csv with config.toml), "
                        "or a CSV with time_s, theta_deg, p_cmd_flexor_kpa, p_cmd_extensor_kpa, brake_cmd_v")
    p.add_argument("--validate", nargs="+", action="extend", default=[], metavar="LOG",
                   help="logs (folders or CSV files) predicted with the fitted parameters but not fitted")
    p.add_argument("--params", metavar="KEY[,KEY...]",
                   help=f"rig keys to fit, in SI units [the key's unit] (default: {','.join(DEFAULT_KEYS)})")
    add_rig_file_option(p)
    p.add_argument("--noise", action="append", default=[], metavar="KEY=VALUE",
                   help=f"a channel's noise level, one standard deviation, instead of estimating it from the log: "
                        f"{', '.join(NOISE_CHANNELS)} (repeatable)")
    p.add_argument("--starts", type=integer(1, 1000), default=4, metavar="N",
                   help="starting points of the first stage (the rig's values, then a Latin hypercube; default 4)")
    p.add_argument("--max-nfev", type=integer(2, 100000), default=60, metavar="N",
                   help="most residual evaluations of one least-squares fit (default 60)")
    p.add_argument("--seed", type=integer(0, 2**32 - 1), default=0, metavar="N", help="seed of the starting points")
    p.add_argument("--workers", type=integer(1, 1024), metavar="N",
                   help="threads replaying the Jacobian's columns (default: all usable cores)")
    p.add_argument("--no-stage", action="store_true",
                   help="fit every key on every channel at once (default: the valve keys on the pressures first)")
    p.add_argument("--brake-bench", metavar="CSV",
                   help="bench data of the brake (voltage_v, torque_nm[, speed_rad_s]): fit its torque map")
    p.add_argument("--muscle-bench", metavar="CSV",
                   help="bench data of one muscle (pressure_kpa, contraction, force_n): fit the static muscle model")
    add_input_limit_option(p)
    add_output_options(p, "rig.toml, identify.json, report.md, report.html and the figures", required=True)
    add_report_options(p, "identify.json")
    p.add_argument("--no-plot", action="store_true", help="skip the figures")
    p.set_defaults(func=run)


def run(args) -> int:
    from pamarm._files import OutputFolder
    from pamarm.commands.common import command_line, progress_for
    from pamarm.io.config import load_rig
    from pamarm.study.identify import IdentifyError, identify, parse_noise, prepare
    from pamarm.study.identify_report import BENCH_FILES, IDENTIFY_FILES, write_identify

    command = command_line()
    keys = [k.strip() for k in args.params.split(",")] if args.params is not None else None
    if keys is not None and not all(keys):
        raise IdentifyError(f"--params {args.params}: an empty key; expected KEY[,KEY...]")
    noise = parse_noise(args.noise)
    with OutputFolder(args.out, IDENTIFY_FILES + BENCH_FILES, command=command, overwrite=args.overwrite) as folder:
        rig = load_rig(args.rig) if args.rig is not None else None
        if not args.logs and not (args.brake_bench or args.muscle_bench):
            raise IdentifyError("name at least one LOG to fit (or bench data: --brake-bench, --muscle-bench)")
        if args.validate and not args.logs:
            raise IdentifyError("--validate: the logs to predict need logs to fit (LOG...)")
        bar = progress_for(args, "identify", unit="step")
        ident, sources = None, {}
        base = rig
        if args.logs:
            cases, val, params, base = prepare(args.logs, args.validate, keys, rig, noise, input_limit(args))
            sources = {c.name: c.log.source for c in cases + val}
            from pamarm._progress import prepare_kernel

            prepare_kernel(base, quiet=args.quiet)
            try:
                ident = identify(cases, params, val, base=base, starts=args.starts, seed=args.seed,
                                 max_nfev=args.max_nfev, workers=args.workers, stage=not args.no_stage,
                                 progress=bar.message)
            finally:
                bar.close()
        bench = bench_fits(args, ident.rig if ident is not None else (base or load_rig(None)), input_limit(args))
        obj = write_identify(folder, ident, command=command, sources=sources, plot=not args.no_plot, bench=bench,
                             fitted=[c.name for c in ident.cases] if ident is not None else [])
    if args.json:
        from pamarm.io.output import json_safe

        sys.stdout.write(json.dumps(json_safe(obj)) + "\n")
    elif not args.quiet:
        for key, e in obj["estimates"].items():
            lo, hi = e["ci95"]
            mark = "" if e["identifiable"] else "  NOT identifiable: " + (e["reason"] or "")
            sys.stdout.write(f"{key} = {e['value']:.6g} [{lo if lo is not None else float('nan'):.6g}, "
                             f"{hi if hi is not None else float('nan'):.6g}] {e['unit']}{mark}\n")
        for role in ("fit", "validation"):
            for name, m in obj[role].items():
                sys.stdout.write(f"{role} {name}: RMS angle {m['rms_angle_deg']:.4g} deg over {m['samples']} samples\n")
        for kind, b in obj.get("bench", {}).items():
            sys.stdout.write(f"bench {kind}: {b['summary']}\n")
        sys.stdout.write(f"status {obj['status']}: {obj['message']}; fitted rig in "
                         f"{folder.path / 'rig.toml'}\n")
    return 0


def bench_fits(args, rig, limit):
    """The static sub-fits of ``--brake-bench`` and ``--muscle-bench`` (docs/identify.md)."""
    out = []
    if args.brake_bench:
        from pamarm.study.bench_fit import fit_brake_bench

        out.append(fit_brake_bench(args.brake_bench, rig, limit=limit))
    if args.muscle_bench:
        from pamarm.study.bench_fit import fit_muscle_bench

        out.append(fit_muscle_bench(args.muscle_bench, rig, limit=limit))
    return out
