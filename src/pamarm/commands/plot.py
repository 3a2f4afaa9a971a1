"""``pamarm plot``: the standard panels of a result folder written by ``pamarm simulate --out``."""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path

from pamarm.commands.common import add_input_limit_option, input_limit

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "plot", help="draw the standard panels of a pamarm simulate --out result (or of a measured-run CSV)",
        description="Draw angle, pressures, muscle forces, brake command and torque, and energies against time "
                    "from RESULT (a folder with timeseries.csv, or a CSV file in the same format) into one PNG.")
    p.add_argument("result", metavar="RESULT", help="result folder (with timeseries.csv) or a CSV file")
    p.add_argument("--out", metavar="FILE.png",
                   help="PNG to write (default: RESULT/panels.png, or the CSV's name with .png); an existing file "
                        "is replaced only if it is a PNG")
    add_input_limit_option(p)
    p.set_defaults(func=run)


def _target_and_section(folder: Path):
    """Desired angle and dissipation section from the folder's config.toml, if there is one."""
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


def _check_out(out: Path, label: str) -> None:
    """A PNG file name in an existing folder, not over a file that is not a PNG."""
    from pamarm.io.output import OutputError

    if out.suffix.lower() != ".png":
        raise OutputError(f"{label}: expected a file name ending in .png")
    parent = out.parent
    if not parent.exists():
        raise OutputError(f"{label}: the folder {parent} does not exist")
    if not parent.is_dir():
        raise OutputError(f"{label}: {parent} is not a folder")
    if out.is_dir():
        raise OutputError(f"{label}: is a directory (give the PNG's file name)")
    if out.exists() or out.is_symlink():
        if not out.is_file():
            raise OutputError(f"{label}: exists and is not a regular file")
        try:
            with open(out, "rb") as fh:
                head = fh.read(len(PNG_SIGNATURE))
        except OSError as exc:
            raise OutputError(f"{label}: exists and cannot be read ({exc.strerror})") from None
        if head != PNG_SIGNATURE:
            raise OutputError(f"{label}: exists and is not a PNG; remove it or choose another file name")


def run(args) -> int:
    from pamarm._files import OutputFolder, remove_stale_temporaries, settled_folder
    from pamarm._text import printable
    from pamarm.figures import figure_png, panels_figure
    from pamarm.io.measured import MeasuredRunError, load_measured_run
    from pamarm.io.output import atomic_write_bytes

    src = Path(args.result)
    shown = printable(str(src), 200)
    is_folder = src.is_dir()
    if is_folder and not (src / "timeseries.csv").is_file():
        raise MeasuredRunError(f"{shown}: no timeseries.csv in this folder (expected a pamarm simulate --out result)")
    default_out = src / "panels.png" if is_folder else src.with_suffix(".png")
    out = Path(args.out) if args.out else default_out
    label = f"--out {printable(str(out), 200)}" if args.out else printable(str(out), 200)
    _check_out(out, label)
    inside = is_folder and out.resolve().parent == src.resolve()
    if inside:  # panels.png joins the folder's set (and a new result there removes it)
        access = OutputFolder(src, [out.name], add=True, label=shown)
    elif is_folder:
        access = settled_folder(src, shown)
    else:
        access = contextlib.nullcontext()
    with access as folder:
        run_ = load_measured_run(src / "timeseries.csv" if is_folder else src, limit=input_limit(args))
        target, section, law = _target_and_section(src) if is_folder else (None, None, None)
        title = f"{shown}" + (f" ({law} law)" if law else "")
        png = figure_png(panels_figure(run_, title=title, target_rad=target, section_rad=section))
        if inside:
            folder.file(out.name).write_bytes(png)
        else:
            remove_stale_temporaries(out.parent, [out.name])
            atomic_write_bytes(out, png)
    sys.stdout.write(f"{printable(str(out))}\n")
    return 0
