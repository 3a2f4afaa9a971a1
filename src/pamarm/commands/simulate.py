"""``pamarm simulate``: one step response of a rig."""

from __future__ import annotations

import json
import sys

from pamarm.commands.common import add_rig_options, rig_from_args


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="simulate the step response of a rig",
                       description="Simulate the step task of a rig (default: the paper's case) and report metrics.")
    add_rig_options(p)
    p.add_argument("--out", metavar="DIR", help="write timeseries.csv, metrics.json, config.toml, response.png")
    p.add_argument("--json", action="store_true", help="print one JSON object of metrics on stdout")
    p.add_argument("--no-plot", action="store_true", help="with --out, skip response.png")
    p.set_defaults(func=run)


def run(args) -> int:
    from pamarm.io.output import RESULT_FILES, prepare_dir, summary, write_result
    from pamarm.sim.engine import SimulationError, simulate

    rig = rig_from_args(args)
    if args.out:
        prepare_dir(args.out, RESULT_FILES)  # fail on an unwritable --out before spending time
    try:
        result = simulate(rig)
        code = 0
    except SimulationError as exc:
        result = exc.result
        sys.stderr.write(f"pamarm: simulation failed: {exc}\n")
        code = 1
    command = ["pamarm", *sys.argv[1:]]
    if args.out:
        png = None
        if not args.no_plot:
            from pamarm.plotting import response_png

            png = response_png(result)
        write_result(result, args.out, command=command, figure_png=png)
    s = summary(result, command)
    if args.json:
        sys.stdout.write(json.dumps(s) + "\n")
    else:
        m = {k: (float("nan") if v is None else v) for k, v in s.items()}  # JSON null (undefined) is NaN here
        sys.stdout.write(
            f"{result.law} law, status {result.status}: overshoot {m['overshoot_deg']:.2f} deg, "
            f"J_v {m['speed_integral_rad']:.4f} rad, J_e {m['difference_area_rad_s']:.4f} rad s, "
            f"settling {m['settling_time_s']:.3f} s, "
            f"final {m['final_angle_deg']:.2f} deg, brake energy {m['brake_energy_j']:.3f} J\n"
        )
    return code
