"""``pamarm plot``: the standard panels of a result folder written by ``pamarm simulate --out``."""

from __future__ import annotations

import sys
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser(
        "plot", help="draw the standard panels of a pamarm simulate --out result (or of a measured-run CSV)",
        description="Draw angle, pressures, muscle forces, brake command and torque, and energies against time "
                    "from RESULT (a folder with timeseries.csv, or a CSV file in the same format) into one PNG.")
    p.add_argument("result", metavar="RESULT", help="result folder (with timeseries.csv) or a CSV file")
    p.add_argument("--out", metavar="FILE", help="PNG to write (default: RESULT/panels.png, or CSV name + .png)")
    p.set_defaults(func=run)


def _target_and_section(folder: Path):
    """Desired angle and dissipation section from the folder's config.toml, if there is one."""
    config = folder / "config.toml"
    if not config.is_file():
        return None, None, None
    from pamarm.io.config import load_rig

    rig = load_rig(config)
    law = None
    metrics = folder / "metrics.json"
    if metrics.is_file():
        import json

        try:
            law = json.loads(metrics.read_text()).get("law")
        except (ValueError, OSError):
            law = None
    law = law or rig.controller.law
    return rig.task.target, (rig.controller.dissipation_section if law != "none" else None), law


def run(args) -> int:
    from pamarm.figures import figure_png, panels_figure
    from pamarm.io.measured import MeasuredRunError, load_measured_run
    from pamarm.io.output import atomic_write_bytes, OutputError

    src = Path(args.result)
    if src.is_dir():
        csv_path, folder = src / "timeseries.csv", src
        if not csv_path.is_file():
            raise MeasuredRunError(f"{src}: no timeseries.csv in this folder (expected a pamarm simulate --out result)")
        default_out = src / "panels.png"
    else:
        csv_path, folder = src, src.parent
        default_out = src.with_suffix(".png")
    run_ = load_measured_run(csv_path)
    target, section, law = _target_and_section(folder) if src.is_dir() else (None, None, None)
    out = Path(args.out) if args.out else default_out
    if not out.parent.is_dir():
        raise OutputError(f"--out {out}: the folder {out.parent} does not exist")
    if out.exists() and not out.is_file():
        raise OutputError(f"--out {out}: exists and is not a file (give the PNG's file name)")
    title = f"{src}" + (f" ({law} law)" if law else "")
    atomic_write_bytes(out, figure_png(panels_figure(run_, title=title, target_rad=target, section_rad=section)))
    sys.stdout.write(f"{out}\n")
    return 0
