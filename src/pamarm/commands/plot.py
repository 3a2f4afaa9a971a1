"""``pamarm plot``: the standard panels of a run (a ``pamarm simulate --out`` folder or a
measured-run CSV), or of several runs overlaid."""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path

from pamarm.commands.common import add_input_limit_option, add_output_options, add_report_options, input_limit

FIGURE = "panels.png"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "plot", help="draw the standard panels of one run, or of several runs overlaid",
        description="Draw angle, pressures, muscle forces, brake command and torque, and energies against time "
                    "from each RUN (a folder with timeseries.csv written by pamarm simulate --out, or a CSV file in "
                    "the measured-run format) into panels.png; several runs are overlaid, one colour each. Without "
                    "--out, one RUN folder gets RUN/panels.png and one CSV gets NAME.png beside it.")
    p.add_argument("runs", nargs="+", metavar="RUN", help="result folder (with timeseries.csv) or measured-run CSV")
    add_output_options(p, "panels.png (needed for several runs)")
    add_report_options(p, "the figure's path")
    add_input_limit_option(p)
    p.set_defaults(func=run)


def _folder_info(folder: Path):
    """Desired angle, dissipation section and law from a result folder's config.toml and metrics.json."""
    from pamarm._files import TEXT_FILE_LIMIT, read_user_bytes
    from pamarm.io.config import load_rig

    config = folder / "config.toml"
    if not config.is_file():
        return None, None, None
    rig = load_rig(config)
    law = None
    metrics = folder / "metrics.json"
    if metrics.is_file():
        try:
            law = json.loads(read_user_bytes(metrics, str(metrics), "JSON file", ValueError,
                                             limit=TEXT_FILE_LIMIT)).get("law")
        except (ValueError, OSError, AttributeError):
            law = None
    law = law if isinstance(law, str) else rig.controller.law
    return rig.task.target, (rig.controller.dissipation_section if law != "none" else None), law


def _check_png(out: Path, label: str, overwrite: bool) -> None:
    """The PNG beside a CSV: in an existing folder, and replaced only with --overwrite."""
    from pamarm.io.output import OutputError

    if out.is_dir():
        raise OutputError(f"{label}: is a directory")
    if out.exists() or out.is_symlink():
        if not out.is_file():
            raise OutputError(f"{label}: exists and is not a regular file")
        if not overwrite:
            raise OutputError(f"{label}: exists; pass --overwrite to replace it, or give --out DIR")


def run(args) -> int:
    from pamarm._files import OutputFolder, remove_stale_temporaries, settled_folder
    from pamarm._text import printable
    from pamarm.figures import figure_png, overlay_figure, panels_figure
    from pamarm.io.measured import MeasuredRunError, load_measured_run
    from pamarm.io.output import OutputError, atomic_write_bytes

    sources = [Path(r) for r in args.runs]
    for src in sources:
        if src.is_dir() and not (src / "timeseries.csv").is_file():
            raise MeasuredRunError(f"{printable(str(src), 200)}: no timeseries.csv in this folder (expected a pamarm "
                                   f"simulate --out result)")
    if len(sources) > 1 and args.out is None:
        raise OutputError(f"--out: needed to overlay {len(sources)} runs (the figure goes to DIR/{FIGURE})")
    out_dir = Path(args.out) if args.out is not None else None
    if out_dir is not None and out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"--out {printable(str(out_dir), 200)}: exists and is not a folder (--out is the folder "
                          f"{FIGURE} goes into)")
    single = sources[0]
    # where the figure goes: into a result folder it describes (joining that folder's set), a folder
    # of its own, or beside the one CSV
    inside = len(sources) == 1 and single.is_dir() and (out_dir is None or out_dir.resolve() == single.resolve())
    if inside:
        figure_path = single / FIGURE
        access = OutputFolder(single, [FIGURE], add=True, label=printable(str(single), 200), overwrite=args.overwrite)
    elif out_dir is not None:
        if any(src.is_dir() and src.resolve() == out_dir.resolve() for src in sources):
            raise OutputError(f"--out {printable(str(out_dir), 200)}: is one of the runs; an overlay of several runs "
                              f"goes into a folder of its own")
        figure_path = out_dir / FIGURE
        access = OutputFolder(out_dir, [FIGURE], overwrite=args.overwrite)
    else:
        figure_path = single.with_suffix(".png")
        _check_png(figure_path, printable(str(figure_path), 200), args.overwrite)
        access = contextlib.nullcontext()
    with access as folder:
        runs, target_rad = [], None
        for src in sources:
            with settled_folder(src, printable(str(src), 200)) if src.is_dir() and not inside \
                    else contextlib.nullcontext():
                loaded = load_measured_run(src / "timeseries.csv" if src.is_dir() else src, limit=input_limit(args))
                target, section, law = _folder_info(src) if src.is_dir() else (None, None, None)
            name = printable(src.name or str(src), 60) + (f" ({law} law)" if law else "")
            runs.append((name, loaded, target, section, law))
            target_rad = target if target_rad is None else target_rad
        if len(runs) == 1:
            name, loaded, target, section, law = runs[0]
            fig = panels_figure(loaded, title=printable(str(single), 200) + (f" ({law} law)" if law else ""),
                                target_rad=target, section_rad=section)
        else:
            targets = {round(r[2], 9) for r in runs if r[2] is not None}
            fig = overlay_figure([(r[0], r[1]) for r in runs], title=f"{len(runs)} runs",
                                 target_rad=target_rad if len(targets) == 1 else None)
        png = figure_png(fig)
        if folder is not None:
            folder.file(FIGURE).write_bytes(png)
        else:
            remove_stale_temporaries(figure_path.parent, [figure_path.name])
            atomic_write_bytes(figure_path, png)
    if args.json:
        sys.stdout.write(json.dumps({"figure": str(figure_path), "runs": [str(s) for s in sources]}) + "\n")
    else:
        sys.stdout.write(f"{printable(str(figure_path))}\n")
    return 0
