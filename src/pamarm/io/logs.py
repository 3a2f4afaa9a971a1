"""Logs to replay: a run's recorded commands and measurements, on the controller's sample grid.

A log (docs/identify.md) is one of

* a folder holding ``run.csv`` (what ``pamarm run --out`` writes) or ``timeseries.csv`` (what
  ``pamarm simulate --out`` writes) beside its ``config.toml``, which gives the task and the
  starting value of every parameter;
* a CSV file in the measured-run format (:mod:`pamarm.io.measured`), the rig then given apart.

It must hold ``time_s``, ``theta_deg`` and the three commands ``p_cmd_flexor_kpa``,
``p_cmd_extensor_kpa``, ``brake_cmd_v``; its samples lie on the rig's control grid (one every
``controller.sample_period``, time zero the step command), a missing sample or a few are held
over (at most :data:`MAX_GAP` periods between two samples). The replay starts at the log's first
sample, from the initial state the rig defines (a ``pamarm run --settle`` log starts before the
step, at rest).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pamarm._files import CSV_FILE_LIMIT
from pamarm._text import printable
from pamarm.io.measured import REQUIRED_COLUMNS, MeasuredRun, MeasuredRunError, cell_text, load_measured_run

#: The columns a replayed log must have
COMMAND_COLUMNS = ("p_cmd_flexor_kpa", "p_cmd_extensor_kpa", "brake_cmd_v")
LOG_COLUMNS = REQUIRED_COLUMNS + COMMAND_COLUMNS
#: The files a log folder may hold its samples in, in the order they are looked for
LOG_FILES = ("run.csv", "timeseries.csv")
#: At most this many control periods between two samples (the commands are held over the gap)
MAX_GAP = 5
#: A sample off the control grid by more than this fraction of a period is refused
GRID_TOLERANCE = 0.2
#: The measured channels a log may hold (signal names), beside the angle
CHANNELS = ("theta", "p_flexor", "p_extensor", "f_flexor", "f_extensor")


class LogError(MeasuredRunError):
    """A log cannot be replayed (the message names the file, the line, the column and the problem)."""


@dataclass(frozen=True, eq=False)
class ReplayLog:
    """A log on the control grid: ``index`` is each sample's control sample number from the log's
    first (``commands`` has one row per control sample from 0 to ``index[-1]``, held over gaps),
    ``start`` the time of sample 0 [s] (negative for a log that starts before the step);
    ``measured`` holds the channels present (SI, one value per sample), ``rig`` the log's rig (from
    its ``config.toml``, else None), ``name`` a short label."""

    name: str
    source: str
    run: MeasuredRun
    index: np.ndarray
    start: float
    commands: np.ndarray
    measured: dict[str, np.ndarray] = field(default_factory=dict)
    rig: object = None
    config: str | None = None

    @property
    def samples(self) -> int:
        return len(self.index)

    @property
    def duration(self) -> float:
        return float(self.run.time[-1] - self.run.time[0])


def find_log_file(path: str | Path) -> tuple[Path, Path | None]:
    """(CSV file, config.toml or None) of a log given as a folder or a CSV file."""
    p = Path(path)
    shown = printable(str(p), 200)
    if p.is_dir():
        for name in LOG_FILES:
            if (p / name).is_file():
                config = p / "config.toml"
                return p / name, config if config.is_file() else None
        raise LogError(f"{shown}: no {' or '.join(LOG_FILES)} in this folder (expected a pamarm run --out or pamarm "
                       f"simulate --out folder)")
    if not p.exists():
        raise LogError(f"{shown}: no such file or folder")
    return p, None


def load_log(path: str | Path, rig=None, *, limit: int = CSV_FILE_LIMIT, min_samples: int = 2) -> ReplayLog:
    """Read a log (a folder or a CSV file, see the module docstring) and place it on the control
    grid of ``rig`` (default: the folder's ``config.toml``; a CSV file needs ``rig``). Raises
    :class:`LogError` (or the rig file's error) with one line on the first fault."""
    from pamarm.io.config import load_rig
    from pamarm.sim.replay import commands_array

    csv_path, config = find_log_file(path)
    own_rig = load_rig(config) if config is not None else None
    grid_rig = rig if rig is not None else own_rig
    where = printable(str(csv_path), 200)
    if grid_rig is None:
        raise LogError(f"{where}: a CSV log has no config.toml beside it: give the rig it was recorded on (--rig)")
    try:
        run = load_measured_run(csv_path, limit=limit, required=LOG_COLUMNS)
    except LogError:
        raise
    except MeasuredRunError as exc:
        raise LogError(str(exc)) from None
    period = grid_rig.controller.sample_period
    time, lines = run.time, run.lines
    if len(time) < max(min_samples, 2):
        raise LogError(f"{where}: {len(time)} samples; at least {max(min_samples, 2)} are needed "
                       f"({max(min_samples, 2) * period:g} s at controller.sample_period = {period:g} s)")
    steps = np.diff(time) / period
    median = float(np.median(steps))
    if abs(median - 1.0) > 0.02:
        i = int(np.argmax(np.abs(steps - 1.0) > 0.02)) + 1
        raise LogError(f"{where}:{int(lines[i])}: column time_s: the samples are {median * period:.6g} s apart "
                       f"(median), but controller.sample_period = {period:g} s; a log must be recorded at the rig's "
                       f"control rate")
    # the grid is anchored at time zero (the step command), as the controller counts its samples
    k0 = int(round(time[0] / period))
    rel = time / period - k0
    index = np.rint(rel).astype(np.int64)
    off = np.abs(rel - index)
    bad = np.flatnonzero(off > GRID_TOLERANCE)
    if bad.size:
        i = int(bad[0])
        raise LogError(f"{where}:{int(lines[i])}: column time_s: {cell_text(time[i])} s is {off[i]:.2f} periods off the "
                       f"control grid (controller.sample_period = {period:g} s from time 0)")
    gaps = np.diff(index)
    if np.any(gaps < 1):
        i = int(np.flatnonzero(gaps < 1)[0]) + 1
        raise LogError(f"{where}:{int(lines[i])}: column time_s: {cell_text(time[i])} s falls in the same control "
                       f"period as the sample before it")
    if np.any(gaps > MAX_GAP):
        i = int(np.flatnonzero(gaps > MAX_GAP)[0]) + 1
        raise LogError(f"{where}:{int(lines[i])}: column time_s: a gap of {int(gaps[i - 1])} control periods "
                       f"({cell_text(time[i - 1])} to {cell_text(time[i])} s); at most {MAX_GAP} are held over")
    # the commands at every control sample, each held until the next logged one
    held = np.repeat(np.arange(len(index)), np.diff(np.append(index, index[-1] + 1)))
    cols = {name: run.columns.get(name) for name in ("p_cmd_flexor", "p_cmd_extensor", "brake_cmd",
                                                      "brake_torque_cmd", "brake_active")}
    commands = commands_array(*(None if cols[n] is None else cols[n][held] for n in cols))
    measured = {c: run.columns[c] for c in CHANNELS if c in run.columns}
    name = printable(Path(path).name or str(path), 60)
    return ReplayLog(name=name, source=str(path), run=run, index=index, start=float(k0 * period),
                     commands=commands, measured=measured, rig=own_rig,
                     config=None if config is None else str(config))


def task_rig(rig, log: ReplayLog):
    """The rig a log is replayed on: ``rig`` with the task (target, stiffness, load, initial angle
    and pressures) of the log's ``config.toml``, the experiment the log recorded; ``rig`` as it
    is for a log without one."""
    if log.rig is None:
        return rig
    return rig.replace(task=log.rig.task.to_dict())


def replay_log(rig, log: ReplayLog, *, throw: bool = True):
    """The :class:`~pamarm.sim.result.SimulationResult` of replaying ``log``'s commands on ``rig``
    (its time is the log's: zero at the step command)."""
    from pamarm.sim import signals as S
    from pamarm.sim.replay import replay

    result = replay(rig, log.commands, throw=False, source=log.source)
    if log.start:
        result.data[:, S.INDEX["time"]] += log.start
    if throw and not result.ok:
        from pamarm.sim.result import SimulationError

        t = result.data[-1, S.INDEX["time"]] if len(result) else log.start
        raise SimulationError(f"replay of {log.name} stopped at t = {t:.4f} s: {result.message}", result)
    return result


def sampled(result, log: ReplayLog, name: str) -> np.ndarray:
    """Signal ``name`` of a replay of ``log`` at the log's samples (NaN past the replay's end)."""
    column = result[name]
    out = np.full(log.samples, np.nan)
    ok = log.index < len(column)
    out[ok] = column[log.index[ok]]
    return out
