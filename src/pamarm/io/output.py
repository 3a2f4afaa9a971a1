"""Writing results: time-series CSV, metrics JSON, resolved config, all written atomically."""

from __future__ import annotations

import io
import json
import math
import os
from pathlib import Path

import numpy as np

from pamarm._files import OutputError, OutputFolder, atomic_output  # noqa: F401 (OutputError: re-exported)
from pamarm.io.config import rig_hash, rig_to_toml
from pamarm.sim import signals as S


def atomic_write_bytes(path: Path, payload: bytes) -> None:
    """Write ``payload`` to ``path`` atomically (see :func:`atomic_output`)."""
    with atomic_output(path) as tmp:
        tmp.write_bytes(payload)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


#: The files :func:`write_result` writes.
RESULT_FILES = ("timeseries.csv", "metrics.json", "config.toml", "response.png")
#: Files later commands draw from a result folder (``pamarm plot``): removed when a new set replaces it.
DERIVED_FILES = ("panels.png",)


def prepare_dir(path: str | Path, files=()) -> Path:
    """Create the output folder ``path`` if needed and check, before anything is written, that it
    is writable and that none of ``files`` in it is in the way (a folder of that name, say), so that
    a run cannot fail half-way through writing and leave old and new files mixed."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"--out {p}: exists and is not a folder (--out is the folder the files go into)")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"--out {p}: cannot create the directory ({exc.strerror})") from None
    if not os.access(p, os.W_OK):
        raise OutputError(f"--out {p}: the directory is not writable")
    for name in files:
        target = p / name
        if target.exists() and not target.is_file():
            raise OutputError(f"--out {p}: {name} exists there and is not a file; remove it or choose another --out")
    return p


def json_safe(value):
    """NaN and infinities become null (JSON has none)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return json_safe(value.item())
    return value


def write_timeseries_csv(data: np.ndarray, fh, block: int = 65536) -> None:
    """Write a result's signals as CSV to the text stream ``fh``, with unit-suffixed headers
    (degrees and kPa at the boundary), in blocks of rows: a long run never holds its whole CSV in
    memory."""
    scales = np.array([s[3] for s in S.SIGNALS])
    fh.write(",".join(s[2] for s in S.SIGNALS) + "\n")
    for i in range(0, len(data), block):
        np.savetxt(fh, data[i:i + block] * scales, delimiter=",", fmt="%.12g")


def timeseries_csv(data: np.ndarray) -> str:
    """The text of :func:`write_timeseries_csv`."""
    buf = io.StringIO()
    write_timeseries_csv(data, buf)
    return buf.getvalue()


def summary(result, command: list[str] | None = None) -> dict:
    """The metrics JSON object of a result, with status and provenance."""
    out = {k: result.metrics.get(k) for k in result.metrics}
    out["status"] = result.status
    out["message"] = result.message
    out["law"] = result.law
    out["provenance"] = dict(result.provenance, rig_sha256=rig_hash(result.rig), seed=result.rig.sensors.seed,
                             command=command)
    out["stats"] = {k: v for k, v in result.stats.items() if k != "kernel_seconds"}
    return json_safe(out)


def result_folder(out_dir: str | Path, command: list[str] | None = None, *, overwrite: bool = False,
                  label: str | None = None, overwrite_label: str = "--overwrite") -> OutputFolder:
    """The staged output folder of :func:`write_result` (open it before the run, to refuse an
    unwritable or busy ``--out``, or one holding an earlier output without ``overwrite``, before
    spending time)."""
    return OutputFolder(out_dir, RESULT_FILES, command=command, stale=DERIVED_FILES, overwrite=overwrite, label=label,
                        overwrite_label=overwrite_label)


def write_result_files(result, folder: OutputFolder, *, command: list[str] | None = None,
                       figure_png: bytes | None = None) -> None:
    """Write ``timeseries.csv``, ``metrics.json``, ``config.toml`` and, if given, the PNG bytes of
    its figure as ``response.png`` into an open :class:`OutputFolder` (they replace the folder's
    files together when it closes; the figure is drawn by the caller: :func:`pamarm.plotting.response_png`)."""
    with open(folder.file("timeseries.csv"), "w", encoding="utf-8", newline="\n") as fh:
        write_timeseries_csv(result.data, fh)
    folder.file("metrics.json").write_text(json.dumps(summary(result, command), indent=2) + "\n", encoding="utf-8")
    folder.file("config.toml").write_text(rig_to_toml(result.rig), encoding="utf-8")
    if figure_png is not None:
        folder.file("response.png").write_bytes(figure_png)


def write_result(result, out_dir: str | Path, *, command: list[str] | None = None, figure_png: bytes | None = None,
                 overwrite: bool = False) -> Path:
    """Write ``timeseries.csv``, ``metrics.json``, ``config.toml`` and, if given, ``response.png``
    into ``out_dir``, as a whole: the folder holds either its previous set or this one (an earlier
    output there is replaced only with ``overwrite``)."""
    with result_folder(out_dir, command, overwrite=overwrite, label=f"out_dir = {str(out_dir)!r}",
                       overwrite_label="overwrite=True") as folder:
        write_result_files(result, folder, command=command, figure_png=figure_png)
    return Path(out_dir)
