"""Run logs written as the run goes: a killed process loses at most the last ``FLUSH_INTERVAL``.

``run.csv`` is in the measured-run format: ``#`` lines are metadata and events, then one header row
with the column names of ``pamarm simulate``'s ``timeseries.csv`` (:mod:`pamarm.sim.signals`), then
one row per control sample; time zero is the step command. ``loop.csv`` holds the timing of every
loop iteration. Rows are handed to the operating system (``write`` + ``flush``) at least every
``FLUSH_INTERVAL`` of run time, so they survive the process being killed.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from pamarm._files import OutputError
from pamarm.runtime.text import untrusted
from pamarm.sim import signals as S

#: Rows reach the operating system at least this often [s of run time] (the issue allows 100 ms).
FLUSH_INTERVAL = 0.05

#: (signal name, format) of the columns of run.csv, in order; the CSV names and units are those of
#: pamarm.sim.signals (degrees and kPa at the boundary).
RUN_COLUMNS = (
    ("time", "%.6f"), ("theta", "%.8g"), ("omega", "%.8g"), ("p_flexor", "%.8g"), ("p_extensor", "%.8g"),
    ("p_cmd_flexor", "%.8g"), ("p_cmd_extensor", "%.8g"), ("f_flexor", "%.8g"), ("f_extensor", "%.8g"),
    ("brake_cmd", "%.8g"), ("brake_torque_cmd", "%.8g"), ("elastic_energy", "%.8g"), ("vibration_energy", "%.8g"),
    ("brake_active", "%.0f"), ("angle_measured", "%.8g"),
)
RUN_HEADER = ",".join(S.SIGNALS[S.INDEX[n]][2] for n, _ in RUN_COLUMNS)
RUN_SCALES = tuple(S.SIGNALS[S.INDEX[n]][3] for n, _ in RUN_COLUMNS)
RUN_FORMAT = ",".join(f for _, f in RUN_COLUMNS) + "\n"

LOOP_HEADER = "seq,time_s,release_monotonic_s,lateness_us,period_us,compute_us,deadline_miss,skipped"
LOOP_FORMAT = "%d,%.6f,%.6f,%.1f,%.1f,%.1f,%d,%d\n"

#: the files of one run's log folder
RUN_FILES = ("run.csv", "loop.csv", "summary.json", "config.toml")
_OWN_TEMP = re.compile(r"^\.(run\.csv|loop\.csv|summary\.json|config\.toml)\..*\.tmp$")


def prepare_log_dir(path: str | Path, overwrite: bool = False) -> Path:
    """The ``--out`` (``--log``) folder, created if needed. A folder that is not empty is refused (an earlier
    run's ``summary.json`` must never sit beside a new ``run.csv``) unless ``overwrite``, which
    first removes an earlier run's files; a folder holding anything else is refused either way,
    so that ``--overwrite`` never deletes a file ``pamarm run`` did not write."""
    p = Path(path)
    shown = untrusted(str(p))
    try:
        p.mkdir(parents=True, exist_ok=True)
        entries = sorted(os.listdir(p))
    except (FileExistsError, NotADirectoryError):
        raise OutputError(f"--out {shown}: exists and is not a directory") from None
    except OSError as exc:
        raise OutputError(f"--out {shown}: cannot create the directory ({exc.strerror or exc})") from None
    if not os.access(p, os.W_OK):
        raise OutputError(f"--out {shown}: the directory is not writable")
    if not entries:
        return p
    names = ", ".join(untrusted(e, 40) for e in entries[:5]) + (", ..." if len(entries) > 5 else "")
    if not overwrite:
        raise OutputError(f"--out {shown}: the folder is not empty (it holds {names}); pass --overwrite to replace "
                          f"an earlier run's log there, or choose another folder")
    foreign = [e for e in entries if not ((e in RUN_FILES and (p / e).is_file() and not (p / e).is_symlink())
                                          or _OWN_TEMP.match(e))]
    if foreign:
        listed = ", ".join(untrusted(e, 40) for e in foreign[:5]) + (", ..." if len(foreign) > 5 else "")
        raise OutputError(f"--out {shown}: --overwrite replaces only an earlier run's log ({', '.join(RUN_FILES)}), "
                          f"and the folder also holds {listed}; choose another folder")
    for e in entries:
        try:
            (p / e).unlink()
        except FileNotFoundError:
            pass
        except OSError as exc:
            raise OutputError(f"--out {shown}: cannot remove the earlier {untrusted(e, 40)} "
                              f"({exc.strerror or exc})") from None
    return p


class _Stream:
    """A log file written as the run goes; a failing disk is an :class:`OutputError` (one line)."""

    def __init__(self, path: Path):
        self.path = path
        try:
            self.fh = open(path, "w", encoding="utf-8", buffering=1 << 16)
        except OSError as exc:
            raise OutputError(f"--out {untrusted(str(path))}: cannot be written ({exc.strerror or exc})") from None
        self.pending: list[str] = []

    def add(self, line: str) -> None:
        self.pending.append(line)

    def flush(self) -> None:
        try:
            if self.pending:
                self.fh.write("".join(self.pending))
                self.pending.clear()
            self.fh.flush()
        except OSError as exc:
            raise OutputError(f"--out {untrusted(str(self.path))}: cannot be written ({exc.strerror or exc})") from None

    def close(self) -> None:
        try:
            self.flush()
        finally:
            try:
                self.fh.close()
            except OSError:
                pass  # the flush above has already reported the failure


class RunLog:
    """The streaming log of one run in directory ``out`` (``run.csv``, ``loop.csv``)."""

    def __init__(self, out: Path, metadata: dict):
        self.dir = Path(out)
        self.run = _Stream(self.dir / "run.csv")
        self.loop = _Stream(self.dir / "loop.csv")
        self.run.add("# pamarm measured run (time zero is the step command)\n")
        for key, value in metadata.items():  # values may come from outside (a port, a path): one escaped line each
            self.run.add(f"# {key}: {json.dumps(value) if not isinstance(value, str) else untrusted(value, 4000)}\n")
        self.run.add(RUN_HEADER + "\n")
        self.loop.add(LOOP_HEADER + "\n")
        self.flush()
        self._last_flush = None

    def row(self, values, timing) -> None:
        """One control sample: ``values`` in SI in the order of RUN_COLUMNS; ``timing`` the loop.csv fields."""
        t = values[0]
        self.run.add(RUN_FORMAT % tuple(v * s for v, s in zip(values, RUN_SCALES)))
        self.loop.add(LOOP_FORMAT % timing)
        if self._last_flush is None:
            self._last_flush = t
        elif t - self._last_flush >= FLUSH_INTERVAL - 1e-12:
            self.flush()
            self._last_flush = t

    def event(self, text: str) -> None:
        """A metadata line (e.g. the safe state and its reason), escaped to one line, handed to the OS at once."""
        self.run.add(f"# {untrusted(text, 4000)}\n")
        self.flush()

    def flush(self) -> None:
        self.run.flush()
        self.loop.flush()

    def close(self) -> None:
        self.run.close()
        self.loop.close()
