"""``pamarm muscle``: a rig's static muscle model, its characteristics, force map and figure."""

from __future__ import annotations

import json
import sys

import numpy as np

from pamarm.commands.common import add_output_options, add_report_options, add_rig_options, rig_from_args

FILES = ("force_map.csv", "force_map.png", "muscle.json")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "muscle", help="show a rig's muscle model: characteristics, force map (CSV) and figure",
        description="Describe the rig's static muscle model (straight_fibre, mckibben or table; docs/muscles.md): "
                    "length, contraction range, force and slack contraction at the highest pressure, threshold "
                    "pressure, chamber volume, a force map's fit residual. With --out, write the model's force map "
                    "as a CSV in the format of the table model (a table copy of any muscle) and a figure.")
    add_rig_options(p, controller=None)
    p.add_argument("--pressures", metavar="KPA,...",
                   help="gauge pressures of the force map [kPa] (default: 6 steps up to pneumatics.max_pressure)")
    p.add_argument("--step", type=float, default=0.01, metavar="EPS",
                   help="contraction step of the force map [1, a ratio] (default 0.01)")
    add_output_options(p, "force_map.csv, force_map.png and muscle.json")
    add_report_options(p, "the characteristics")
    p.set_defaults(func=run)


def _pressures(text: str | None, pmax: float) -> list[float]:
    from pamarm.params import ParameterError

    if text is None:
        return [pmax * k / 6 for k in range(1, 7)]
    try:
        values = [float(v) * 1e3 for v in text.split(",") if v.strip()]
    except ValueError:
        raise ParameterError(f"--pressures {text}: expected comma-separated gauge pressures in kPa") from None
    if not values or any(not (0.0 < v <= 1e7) or not np.isfinite(v) for v in values):
        raise ParameterError(f"--pressures {text}: expected gauge pressures in (0, 10000] kPa")
    return sorted(set(values))


def run(args) -> int:
    from pamarm.io.force_map import write_force_map
    from pamarm.io.output import atomic_write_text, prepare_dir
    from pamarm.models.force_map import force_map_of
    from pamarm.models.muscles import describe
    from pamarm.params import ParameterError
    from pamarm.sim.engine import muscle_table

    rig = rig_from_args(args)
    if not 1e-4 <= args.step <= 0.1:
        raise ParameterError(f"--step {args.step:g}: expected a contraction step in [0.0001, 0.1]")
    pressures = _pressures(args.pressures, rig.pneumatics.max_pressure)
    out = prepare_dir(args.out, FILES) if args.out else None
    if out is not None and not args.overwrite:
        from pamarm._files import check_no_output

        check_no_output(out, FILES, f"--out {out}")
    m = rig.muscle
    table = muscle_table(m)
    info = describe(m, table, rig.pneumatics.max_pressure)
    if out is not None:
        # the table's ends and the multiples of the step between them (round contractions to read)
        inner = args.step * np.arange(1, int(np.floor(table.eps_max / args.step + 1e-9)) + 1)
        eps = np.unique(np.round(np.concatenate([[table.eps_min], inner[inner > table.eps_min], [table.eps_max]]), 12))
        columns = force_map_of(lambda p, e: table.force(p, e), pressures, eps)
        write_force_map(out / "force_map.csv", *columns,
                        comment=f"force map of one {m.model} muscle of {args.rig or 'the built-in rig'}, "
                                f"written by pamarm muscle")
        from pamarm.plotting import force_map_figure, save_figure

        fine = table.eps
        curves = [(f"one {m.model} muscle, {table.total_length * 1e3:g} mm", fine,
                   {p: table.force(p, fine) for p in pressures})]
        points = None
        if m.model == "table":  # the measured points over the fitted law at their pressures
            points = [(m.map_pressure, m.map_contraction, m.map_force)]
            curves[0][2].update({p: table.force(p, fine) for p in sorted(set(m.map_pressure))})
        save_figure(force_map_figure(curves, points=points), out / "force_map.png")
        atomic_write_text(out / "muscle.json", json.dumps(info, indent=2) + "\n")
    if args.json:
        sys.stdout.write(json.dumps(info) + "\n")
    else:
        lines = [
            f"muscle model: {info['model']} ({info['muscles_per_side']} per side), length {info['length_m'] * 1e3:.1f} mm",
            f"table: contraction {info['eps_min']:g} to {info['eps_max']:g}; pressure controller trusts "
            f"({info['operating_range'][0]:g}, {info['operating_range'][1]:g})",
            f"at contraction {info['reference_contraction']:g}: {info['force_at_max_pressure_n']:.1f} N at "
            f"{info['max_pressure_pa'] / 1e3:g} kPa, threshold pressure {info['threshold_pressure_pa'] / 1e3:.1f} kPa, "
            f"stiffness {info['stiffness_slope_m']:.4g} N/m per Pa",
            f"at {info['max_pressure_pa'] / 1e3:g} kPa: "
            + (f"slack from contraction {info['slack_contraction_at_max_pressure']:.4f}"
               if info["slack_contraction_at_max_pressure"] is not None else "pulling over the whole table")
            + f"; chamber volume {info['volume_min_m3'] * 1e6:.1f} to {info['volume_max_m3'] * 1e6:.1f} cm^3",
        ]
        if info["fit_residual_n"] is not None:
            lines.append(f"force map fit: largest misfit {info['fit_residual_n']:.4g} N "
                         f"(muscle.map_tolerance = {m.map_tolerance:g} of the largest force)")
        if out is not None:
            lines.append(f"files in {out}")
        sys.stdout.write("\n".join(lines) + "\n")
    return 0
