"""Does ``pamarm run`` complete, with its default settings, on an ordinary computer that is busy?

    python benchmarks/runtime_reliability.py [--runs 20] [--duration 6] [--load N] [--strict N] [--realtime N]

Runs ``pamarm run --backend sim`` and ``--backend sim:lockstep`` (the paper's case, 1 kHz, the rig
file's default watchdog) ``--runs`` times each while ``--load`` CPU-bound processes (default: one
per core) keep every core busy, and prints per backend the completion rate, the deadline misses,
the late and skipped frames, the p99 period jitter and the largest frame age, and for lockstep the
largest relative difference of every metric from ``pamarm simulate`` (target: 1e-5). ``--strict N``
also runs N ``sim`` runs with the strict profile (the earlier default), and ``--realtime N`` N ``sim``
runs with ``--realtime`` (SCHED_FIFO, where the system grants it), for comparison.

The baseline, measured in the same run under the same load: a bare Python loop sleeping to a 1 kHz
absolute-deadline grid for the same duration (no rig, no controller); the ratio of each backend's
p99 jitter to the bare loop's p99 lateness says how much the runtime adds to what the machine does
anyway. Writes nothing.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import statistics
import subprocess
import sys
import time

import numpy as np

PAMARM = [sys.executable, "-m", "pamarm.cli"]
METRICS = ("speed_integral_rad", "difference_area_rad_s", "squared_error_rad2_s", "overshoot_deg", "settling_time_s",
           "rise_time_s", "t90_s", "final_angle_deg", "final_error_deg", "peak_brake_command_nm", "rms_brake_cmd_v")


def burn() -> None:  # a CPU-bound process: keeps one core busy until it is terminated
    x = 0
    while True:
        x = (x * 1103515245 + 12345) & 0x7FFFFFFF


def bare_loop(duration: float, period: float = 1e-3) -> tuple[float, float]:
    """p99 and max lateness [us] of a bare Python sleep loop on a 1 kHz absolute grid."""
    n = int(duration / period)
    late = np.empty(n)
    t0 = time.monotonic()
    for k in range(1, n + 1):
        due = t0 + k * period
        while True:
            left = due - time.monotonic()
            if left <= 0:
                break
            if left > 1.5e-4:
                time.sleep(left - 1.5e-4)
        late[k - 1] = time.monotonic() - due
    return float(np.percentile(late, 99) * 1e6), float(late.max() * 1e6)


def run_once(backend: str, duration: float, extra=()) -> dict:
    p = subprocess.run([*PAMARM, "run", "--backend", backend, "--duration", str(duration), "--json", *extra],
                       capture_output=True, text=True)
    if p.returncode not in (0, 1):
        raise SystemExit(f"pamarm run --backend {backend} exited {p.returncode}: {p.stderr}")
    return json.loads(p.stdout)


def summarise(name: str, rows: list[dict], bare_p99: float) -> None:
    done = sum(r["complete"] for r in rows)
    misses = [r["deadline_misses"] for r in rows]
    jit = [r["period_jitter_p99_us"] for r in rows if r["period_jitter_p99_us"] is not None]
    age = [r["frame_age_max_us"] for r in rows if r["frame_age_max_us"] is not None]
    late = [r["late_frames"] for r in rows]
    skipped = [r["skipped_frames"] for r in rows]
    reasons = sorted({r["safe_state"] for r in rows if r["safe_state"]})
    print(f"| {name} | {done}/{len(rows)} | {statistics.median(misses):.0f} / {max(misses)} | "
          f"{statistics.median(late):.0f} / {max(late)} | {statistics.median(skipped):.0f} / {max(skipped)} | "
          f"{statistics.median(jit):.0f} / {max(jit):.0f} | {max(age) / 1e3:.1f} | "
          f"{statistics.median(jit) / bare_p99:.2f} |")
    for reason in reasons:
        print(f"|   safe state: {reason} | {sum(r['safe_state'] == reason for r in rows)} runs |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--load", type=int, default=os.cpu_count() or 2, help="CPU-bound processes (default: one per core)")
    ap.add_argument("--strict", type=int, default=0, help="also this many sim runs with safety.profile=strict")
    ap.add_argument("--realtime", type=int, default=0, help="also this many sim runs with --realtime (SCHED_FIFO)")
    a = ap.parse_args()
    sim = json.loads(subprocess.run([*PAMARM, "simulate", "--duration", str(a.duration), "--json"], capture_output=True,
                                    text=True, check=True).stdout)
    hogs = [multiprocessing.Process(target=burn, daemon=True) for _ in range(a.load)]
    for h in hogs:
        h.start()
    try:
        time.sleep(1.0)
        bare_p99, bare_max = bare_loop(a.duration)
        print(f"load: {a.load} CPU-bound processes; load average {os.getloadavg()[0]:.1f}; bare 1 kHz sleep loop: "
              f"lateness p99 {bare_p99:.0f} us, max {bare_max / 1e3:.1f} ms", flush=True)
        results: dict[str, list[dict]] = {}
        plans = [("sim", "sim", (), a.runs), ("sim:lockstep", "sim:lockstep", (), a.runs)]
        if a.strict:
            plans.append(("sim, strict profile", "sim", ("--set", "safety.profile=strict"), a.strict))
        if a.realtime:
            plans.append(("sim, --realtime", "sim", ("--realtime",), a.realtime))
        for name, backend, extra, count in plans:
            rows = results.setdefault(name, [])
            for i in range(count):
                s = run_once(backend, a.duration, extra)
                rows.append(s)
                print(f"{name} {i + 1}: complete {s['complete']}, loops {s['loops']}, misses {s['deadline_misses']}, "
                      f"late {s['late_frames']}, skipped {s['skipped_frames']}, jitter p99 {s['period_jitter_p99_us']} us,"
                      f" frame age max {s['frame_age_max_us']} us, safe state {s['safe_state']}", flush=True)
        load_after = os.getloadavg()[0]
    finally:
        for h in hogs:
            h.terminate()
        for h in hogs:
            h.join()
    print(f"\nload average at the end: {load_after:.1f}")
    print("\n| backend | complete | deadline misses median / max | late frames median / max | skipped median / max | "
          "jitter p99 median / max [us] | largest frame age [ms] | jitter p99 / bare loop's p99 |")
    print("|---|---|---|---|---|---|---|---|")
    for name, rows in results.items():
        summarise(name, rows, bare_p99)
    real = [r for r in results["sim"] if r["complete"]]
    if real:
        rel = lambda k: max(abs(r[k] - sim[k]) / abs(sim[k]) for r in real)  # noqa: E731
        ab = lambda k: max(abs(r[k] - sim[k]) for r in real)  # noqa: E731
        print(f"\nsim (real time) against pamarm simulate, worst over the {len(real)} complete runs (documented "
              f"tolerance: J_v, J_e 5 %, overshoot and final angle 1.5 deg): J_v {rel('speed_integral_rad'):.2%}, "
              f"J_e {rel('difference_area_rad_s'):.2%}, overshoot {ab('overshoot_deg'):.3f} deg, final angle "
              f"{ab('final_angle_deg'):.3f} deg; skipped by the rig itself: median "
              f"{statistics.median(r['rig_skipped_frames'] for r in real):.0f} of "
              f"{statistics.median(r['skipped_frames'] for r in real):.0f} skipped")
    lock = [r for r in results["sim:lockstep"] if r["complete"]]
    if lock:
        print("\nlockstep against pamarm simulate (largest relative difference over the complete runs):")
        worst = 0.0
        for k in METRICS:
            diffs = [abs(r[k] - sim[k]) / max(abs(sim[k]), 1e-12) for r in lock if r[k] is not None and sim[k] is not None]
            if diffs:
                worst = max(worst, max(diffs))
                print(f"  {k}: simulate {sim[k]:.6g}, largest relative difference {max(diffs):.2g}")
        print(f"  worst {worst:.2g}: {'within' if worst <= 1e-5 else 'OUTSIDE'} 1e-5")


if __name__ == "__main__":
    main()
