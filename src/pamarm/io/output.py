"""Writing results: time-series CSV, metrics JSON, resolved config, all written atomically."""

from __future__ import annotations

import io
import json
import math
import os
from pathlib import Path

import numpy as np

from pamarm._files import OutputError, atomic_output  # noqa: F401 (OutputError: re-exported)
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


def prepare_dir(path: str | Path, files=()) -> Path:
    """Create the output folder ``path`` if needed and check, before anything is written, that it
    is writable and that none of ``files`` in it is in the way (a folder of that name, say), so that
    a run cannot fail half-way through writing and leave old and new files mixed."""
    p = Path(path)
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


def timeseries_csv(data: np.ndarray) -> str:
    """CSV text of a result's signals with unit-suffixed headers (degrees and kPa at the boundary)."""
    scales = np.array([s[3] for s in S.SIGNALS])
    header = ",".join(s[2] for s in S.SIGNALS)
    buf = io.StringIO()
    np.savetxt(buf, data * scales, delimiter=",", header=header, comments="", fmt="%.10g")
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


def write_result(result, out_dir: str | Path, *, command: list[str] | None = None, figure_png: bytes | None = None) -> Path:
    """Write ``timeseries.csv``, ``metrics.json``, ``config.toml`` and, if given, the PNG bytes of
    its figure as ``response.png`` into ``out_dir`` (the figure is drawn by the caller:
    :func:`pamarm.plotting.response_png`)."""
    d = prepare_dir(out_dir, RESULT_FILES)
    atomic_write_text(d / "timeseries.csv", timeseries_csv(result.data))
    atomic_write_text(d / "metrics.json", json.dumps(summary(result, command), indent=2) + "\n")
    atomic_write_text(d / "config.toml", rig_to_toml(result.rig))
    if figure_png is not None:
        atomic_write_bytes(d / "response.png", figure_png)
    return d
