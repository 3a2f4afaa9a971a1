"""The streaming run log: measured-run format, and at most 100 ms lost if the process dies."""

import numpy as np

from pamarm.runtime.log import FLUSH_INTERVAL, RUN_COLUMNS, RUN_HEADER, RunLog
from pamarm.sim import signals as S


def on_disk_rows(path):
    """What another process would read now (the writer has not closed the file)."""
    lines = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
    return lines[0].split(","), [list(map(float, ln.split(","))) for ln in lines[1:]]


def test_header_uses_the_simulation_column_names(tmp_path):
    log = RunLog(tmp_path, {"backend": "sim"})
    header, rows = on_disk_rows(tmp_path / "run.csv")
    csv_names = {s[2] for s in S.SIGNALS}
    assert header[:2] == ["time_s", "theta_deg"]
    assert set(header) <= csv_names and header == RUN_HEADER.split(",")
    assert rows == []
    log.close()


def test_rows_reach_the_file_within_100_ms_of_run_time(tmp_path):
    assert FLUSH_INTERVAL <= 0.1
    log = RunLog(tmp_path, {})
    period = 1e-3
    worst = 0.0
    for k in range(400):
        t = k * period
        values = np.zeros(len(RUN_COLUMNS))
        values[0], values[1] = t, 0.01 * k
        log.row(values, (k, t, 0.0, 0.0, 1000.0, 10.0, 0, 0))
        _, rows = on_disk_rows(tmp_path / "run.csv")
        lost = t - (rows[-1][0] if rows else -period)
        worst = max(worst, lost)
    assert worst <= 0.1
    assert worst >= FLUSH_INTERVAL - 2 * period  # it does buffer (no write per row)
    log.event("safe state at t = 0.4 s: test")
    text = (tmp_path / "run.csv").read_text()
    assert text.rstrip().endswith("# safe state at t = 0.4 s: test")  # events go out at once, after all rows
    _, rows = on_disk_rows(tmp_path / "run.csv")
    assert len(rows) == 400 and abs(rows[-1][1] - 3.99 * 180 / np.pi) < 1e-4  # theta in degrees at the boundary
    log.close()


def test_a_rig_log_is_a_measured_run_that_plot_and_reproduce_read(tmp_path):
    """What `pamarm run` writes is what `pamarm reproduce --experiment` and `pamarm plot` read."""
    import subprocess
    import sys

    from pamarm.io.measured import load_measured_run

    relaxed = ["--set", "safety.frame_timeout=0.5", "--set", "safety.max_deadline_misses=100000",
               "--set", "safety.command_timeout=5"]
    p = subprocess.run([sys.executable, "-m", "pamarm.cli", "run", "--backend", "sim:lockstep", "--duration", "0.5",
                        "--log", str(tmp_path / "log"), "--json", *relaxed], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    run = load_measured_run(tmp_path / "log" / "run.csv")
    assert run.time[0] == 0.0 and run.time[-1] == np.float64(0.5)
    assert run.metadata.get("backend") == "sim:lockstep"
    q = subprocess.run([sys.executable, "-m", "pamarm.cli", "plot", str(tmp_path / "log" / "run.csv"), "--out",
                        str(tmp_path / "fig")], capture_output=True, text=True, timeout=120)
    assert q.returncode == 0, q.stderr
    assert (tmp_path / "fig" / "panels.png").stat().st_size > 10_000
