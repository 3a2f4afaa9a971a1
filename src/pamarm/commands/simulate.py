"""``pamarm simulate``: one step response of a rig."""

from __future__ import annotations

import contextlib
import json
import sys

from pamarm.commands.common import (add_cost_option, add_input_limit_option, add_output_options, add_report_options,
                                   add_rig_options, input_limit, prepare, rig_from_args)


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="simulate the step response of a rig",
                       description="Simulate the step task of a rig (default: the paper's case) and report metrics.")
    add_rig_options(p)
    add_output_options(p, "timeseries.csv, metrics.json, config.toml and response.png")
    add_report_options(p, "the metrics, status and provenance")
    p.add_argument("--inputs", metavar="LOG",
                   help="replay the commands recorded in LOG (a pamarm run --out or simulate --out folder, or a CSV "
                        "with time_s, theta_deg, p_cmd_flexor_kpa, p_cmd_extensor_kpa, brake_cmd_v) instead of the "
                        "controllers; without --rig, a folder's config.toml is the rig")
    add_input_limit_option(p)
    p.add_argument("--no-plot", action="store_true", help="with --out, skip response.png")
    add_cost_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from pamarm import cost
    from pamarm.errors import failure_line
    from pamarm._files import check_free_space
    from pamarm.io.output import result_folder, summary, write_result_files
    from pamarm.sim.engine import SimulationError, simulate

    log = None
    if args.inputs is not None:
        from pamarm.io.logs import find_log_file, load_log
        from pamarm.params import ParameterError

        if args.duration is not None:
            raise ParameterError(f"--duration {args.duration:g}: a replay lasts as long as its log (--inputs); "
                                 f"leave --duration out")

        _, config = find_log_file(args.inputs)
        if args.rig is None and config is not None:
            args.rig = str(config)  # the log's own rig
            rig = rig_from_args(args)
        else:  # the rig's physics with the log's experiment (its task), then the options
            rig = rig_from_args(args, task_from=config)
        log = load_log(args.inputs, rig, limit=input_limit(args))
        rig = rig.replace(sim={"duration": max(int(log.index[-1]), 1) * rig.controller.sample_period})
    else:
        rig = rig_from_args(args)
    need = cost.check_rig(rig, allow_large=args.allow_large)
    command = ["pamarm", *sys.argv[1:]]
    # the folder is opened (created, locked, checked) before the run: an unwritable, busy or too
    # small --out fails before any time is spent, and the files replace the old ones together
    with result_folder(args.out, command, overwrite=args.overwrite) if args.out else contextlib.nullcontext() as out:
        if out is not None:
            check_free_space(args.out, need.csv_bytes, out.label)
        prepare(args, rig)
        try:
            if log is not None:
                from pamarm.io.logs import replay_log

                result = replay_log(rig, log)
            else:
                result = simulate(rig)
            code = 0
        except SimulationError as exc:
            result = exc.result
            sys.stderr.write(failure_line(exc) + "\n")
            code = 1
        if out is not None:
            png = None
            if not args.no_plot:
                from pamarm.plotting import response_png

                png = response_png(result)
            write_result_files(result, out, command=command, figure_png=png)
    s = summary(result, command)
    if log is not None:
        s["replay"] = replay_summary(result, log)
    if args.json:
        sys.stdout.write(json.dumps(s) + "\n")
    else:
        m = {k: (float("nan") if v is None else v) for k, v in s.items()}  # JSON null (undefined) is NaN here
        if log is not None:
            r = s["replay"]
            sys.stdout.write(f"replay of {r['samples']} samples of {log.name}, status {result.status}: RMS angle "
                             f"difference to the log {r['rms_angle_deg']:.4g} deg (largest {r['max_angle_deg']:.4g} "
                             f"deg), final {m['final_angle_deg']:.2f} deg\n")
            return code
        sys.stdout.write(
            f"{result.law} law, status {result.status}: overshoot {m['overshoot_deg']:.2f} deg, "
            f"J_v {m['speed_integral_rad']:.4f} rad, J_e {m['difference_area_rad_s']:.4f} rad s, "
            f"settling {m['settling_time_s']:.3f} s, "
            f"final {m['final_angle_deg']:.2f} deg, brake energy {m['brake_energy_j']:.3f} J\n"
        )
    return code


def replay_summary(result, log) -> dict:
    """How the replay compares with the log's angle: samples, RMS and largest difference [deg]."""
    import numpy as np

    from pamarm.io.logs import sampled
    from pamarm.units import DEG_PER_RAD

    diff = (sampled(result, log, "theta") - log.measured["theta"]) * DEG_PER_RAD
    diff = diff[np.isfinite(diff)]
    return {"log": log.source, "samples": int(log.samples),
            "rms_angle_deg": float(np.sqrt(np.mean(diff ** 2))) if diff.size else None,
            "max_angle_deg": float(np.max(np.abs(diff))) if diff.size else None}
