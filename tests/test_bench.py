"""pamarm bench: every figure is measured and consistent (short runs; speed itself is for benchmarks/)."""

import json
import os

import pytest

from pamarm.cli import main

KEYS = ("single_run_ms", "single_simulate_ms", "solve_ivp_ms", "speedup_vs_solve_ivp", "cold_simulate_s",
        "process_start_s", "sweep_runs_per_s", "sweep_runs_per_s_per_core", "sweep_peak_mb", "cores")


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "pamarm.cli", "bench", "--json", "--duration", "0.2", "--repeat", "3",
                           "--cold-repeat", "1", "--sweep-cases", "6", "--workers", "2", "--no-first-run"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout), proc.stderr


def test_bench_json_has_every_figure_and_they_agree(figures):
    fig, err = figures
    for k in KEYS:
        assert k in fig and fig[k] > 0, k
    assert fig["cores"] == len(os.sched_getaffinity(0))
    assert fig["steps"] == 200 and fig["duration_s"] == 0.2 and fig["scheme"] == "midpoint"  # 0.2 s at dt 1 ms
    assert "first_run_s" not in fig  # --no-first-run
    assert fig["speedup_vs_solve_ivp"] == pytest.approx(fig["solve_ivp_ms"] / fig["single_run_ms"], rel=1e-12)
    assert fig["single_run_ms"] <= fig["single_run_median_ms"]
    assert fig["single_run_ms"] < fig["single_simulate_ms"]  # the kernel is part of the whole call
    assert fig["solve_ivp_ms"] > fig["single_run_ms"]
    assert fig["sweep_cases"] == 6 and fig["sweep_ok"] == 6 and fig["sweep_workers"] == 2
    assert fig["sweep_peak_mb"] > 20  # at least the interpreter with numpy and numba
    assert fig["sweep_runs_per_s"] == pytest.approx(6 / fig["sweep_seconds"], rel=1e-6)
    assert fig["sweep_runs_per_s_per_core"] == pytest.approx(fig["sweep_runs_per_s"] / 2, rel=1e-12)
    assert fig["sweep_steady_runs_per_s_per_core"] >= 0.0  # 0 when the cases fill no more chunks than workers + 1
    assert 0.0 < fig["sweep_utilization"] <= 1.0
    for stage in ("warm kernel", "solve_ivp", "cold", "process start", "sweep"):  # progress on stderr
        assert stage in err


def test_bench_rejects_bad_counts(capsys):
    assert main(["bench", "--repeat", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--repeat 0" in err[0]


def _on_a_terminal(cmd, env):
    """Run ``cmd`` with stderr on a pseudo-terminal (as at a shell); returns (code, stdout, stderr)."""
    import pty
    import subprocess

    master, slave = pty.openpty()
    try:
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=slave, env=env, timeout=600, text=True)
        os.close(slave)
        slave = -1
        chunks = []
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the child's side is closed and drained
                break
            if not data:
                break
            chunks.append(data)
    finally:
        if slave >= 0:
            os.close(slave)
        os.close(master)
    return proc.returncode, proc.stdout, b"".join(chunks).decode().replace("\r\n", "\n")


def test_a_first_run_says_it_is_compiling_and_a_later_one_does_not(tmp_path):
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    cmd = [sys.executable, "-m", "pamarm.cli", "simulate", "--duration", "0.05", "--json"]
    code, out, err = _on_a_terminal(cmd, env)
    assert code == 0, err
    assert "compiling the simulation kernel" in err and len(err.strip().splitlines()) == 1
    code, later, err = _on_a_terminal(cmd, env)
    assert code == 0 and err.strip() == ""
    assert json.loads(later) == json.loads(out)


def test_the_kernel_benchmark_times_the_floor_with_the_steps_of_each_case():
    """``benchmarks/bench_kernel.py --floor``: every case is run and reported with its own steps
    and law (the floor's runs are one step a control sample, the old default five; brake off is the
    law ``none``), and the ratios are printed (timing itself is not checked here)."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_kernel.py"
    proc = subprocess.run([sys.executable, str(script), "--floor", "--repeat", "1", "--rounds", "1"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    runs = {name: (int(n), law) for name, n, law in
            re.findall(r"^(.+?): best [0-9.]+ ms, median [0-9.]+ ms over 1 runs; (\d+) steps, .* law (\w+)$",
                       proc.stdout, re.M)}
    assert runs == {"midpoint, dt 1 ms (default)": (6000, "energy"),
                    "euler, dt 0.2 ms (default before 0.2)": (30000, "energy"),
                    "midpoint, dt 1 ms, brake off": (6000, "none"), "euler, dt 1 ms (floor)": (6000, "energy"),
                    "euler, dt 1 ms, brake off (floor)": (6000, "none")}, proc.stdout
    floor, target = map(float, re.search(r"the floor is ([0-9.]+) of the default; the 0.5 ms target is ([0-9.]+)",
                                         proc.stdout).groups())
    assert floor > 0 and target > 0
