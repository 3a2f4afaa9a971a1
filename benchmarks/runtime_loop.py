"""1 kHz loop statistics of ``pamarm run`` on the paper's case, and its agreement with ``pamarm simulate``.

    python benchmarks/runtime_loop.py [--duration 6] [--repeats 3] [--realtime]

Runs the paper's case (energy law, theta_alpha = 30 deg, 6 s) at 1 kHz on the ``sim`` backend
(the plant in its own process over UDP, keeping its own clock), on ``sim:lockstep``, and through
the serial protocol against ``pamarm rig-emulator`` on a pseudo-terminal. The watchdog is relaxed
(frame timeout 0.5 s, no deadline-miss limit, rig command timeout 5 s) so that a loaded machine's
stalls are measured rather than ending the run. Prints one line per run and a table of the metric
differences against the simulation; writes nothing.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

PAMARM = [sys.executable, "-m", "pamarm.cli"]
RELAXED = ["--set", "safety.frame_timeout=0.5", "--set", "safety.max_deadline_misses=100000",
           "--set", "safety.command_timeout=5"]
METRICS = ("speed_integral_rad", "difference_area_rad_s", "overshoot_deg", "settling_time_s", "rise_time_s",
           "final_angle_deg", "peak_brake_command_nm", "rms_brake_cmd_v")
LOOP = ("loops", "deadline_misses", "period_jitter_p50_us", "period_jitter_p99_us", "period_jitter_max_us",
        "compute_p99_us")


def run_json(args):
    p = subprocess.run([*PAMARM, *args], capture_output=True, text=True)
    if p.returncode not in (0, 1):
        raise SystemExit(p.stderr)
    return json.loads(p.stdout)


def serial_run(duration, extra):
    emu = subprocess.Popen([*PAMARM, "rig-emulator", "--duration", str(duration), *RELAXED, *extra], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    port = emu.stdout.readline().strip()
    try:
        return run_json(["run", "--backend", f"serial:{port}", "--duration", str(duration), "--json", *RELAXED, *extra])
    finally:
        emu.wait(timeout=30)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--realtime", action="store_true", help="pass --realtime to pamarm run and pamarm rig-emulator")
    ap.add_argument("--backends", default="sim,sim:lockstep,serial", help="comma-separated subset to run")
    a = ap.parse_args()
    extra = ["--realtime"] if a.realtime else []
    sim = run_json(["simulate", "--duration", str(a.duration), "--json"])
    rows = []
    chosen = a.backends.split(",")
    for backend in chosen:
        for i in range(a.repeats):
            if backend == "serial":
                s = serial_run(a.duration, extra)
            else:
                s = run_json(["run", "--backend", backend, "--duration", str(a.duration), "--json", *RELAXED, *extra])
            rows.append((backend, s))
            print(backend, i, {k: s[k] for k in LOOP}, "safe_state:", s["safe_state"], flush=True)
    print("\nmetric differences run - simulate (max |diff| over the repeats):")
    print("| metric | simulate | " + " | ".join(chosen) + " |")
    for k in METRICS:
        cells = []
        for b in chosen:
            diffs = [abs(s[k] - sim[k]) for bb, s in rows if bb == b and s[k] is not None and sim[k] is not None]
            cells.append(f"{max(diffs):.2g}" if diffs else "n/a")
        print(f"| {k} | {sim[k]:.4g} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
