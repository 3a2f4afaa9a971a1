"""How fast every injected fault reaches the safe state, at 1 kHz with the default settings.

    python benchmarks/runtime_faults.py [--repeats 5] [--at 1.0] [--load N] [--realtime]

For each fault of the simulated rig (dropout, nan, frozen, stale, crc, delay beyond the budget,
range, exit) and for the rig process killed, runs the paper's case at 1 kHz on ``--backend sim``
with the rig file's default watchdog, injects the fault ``--at`` seconds after the step, and
measures the time from its onset (the due time of the first faulty sample; for a kill, of the first
sample the dead rig does not send) to the safe command written. It is compared with the budget
the watchdog applies to that fault (the frame timeout for a missing or late frame or a dead rig;
``frozen_frames`` samples for frozen readings; one period for a stale frame, the first repeat;
nothing for a bad frame, which trips when it arrives) plus one period, and with the rig's hazard
budget plus one period.

The frozen fault runs with ``safety.frozen_frames = 50`` (the check is off by default) and a little
sensor noise (a noise-free simulated arm at rest reads bit-identical values, which the check would
rightly call frozen). ``--load N`` adds N CPU-bound processes; ``--realtime`` runs the loop and the
simulated rig with SCHED_FIFO (where the system grants it). Prints one line per run and a table
per fault; writes nothing.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import signal
import statistics
import time

FAULTS = ("dropout", "nan", "frozen", "stale", "crc", "delay", "range", "exit", "killed")
FROZEN_FRAMES = 50
DELAY = 0.2  # s: beyond the 80 ms frame timeout and the 96.6 ms hazard budget


def burn() -> None:
    x = 0
    while True:
        x = (x * 1103515245 + 12345) & 0x7FFFFFFF


def one(rig, kind: str, at: float):
    """(report, onset [s of run time]) of one run with fault ``kind`` at ``at``."""
    from pamarm.runtime.backends import SimBackend
    from pamarm.runtime.loop import run_loop
    from pamarm.runtime.plant import Fault

    if kind == "frozen":  # the check on, and ADC-like noise so that only the fault freezes the readings
        rig = rig.replace(safety={"frozen_frames": FROZEN_FRAMES},
                          sensors={"angle_noise": 1e-6, "force_noise": 0.01, "pressure_noise": 1.0})

    fault = None if kind == "killed" else Fault(kind, at, DELAY if kind == "delay" else 0.0)
    backend = SimBackend(rig, fault=fault)
    killed = []

    def kill_at_onset(t_run, *_):
        if kind == "killed" and t_run >= at and not killed:
            os.kill(backend.pid, signal.SIGKILL)
            killed.append(t_run)

    try:
        backend.open(rig.controller.sample_period, rig.safety.command_timeout)
        report = run_loop(rig, backend, progress=kill_at_onset)
    finally:
        backend.close()
    # the onset of a kill is the first sample the dead rig does not send, as for dropout and exit
    return report, (killed[0] + rig.controller.sample_period if killed else at)


def allowed(rig, kind: str) -> float:
    s, period = rig.safety, rig.controller.sample_period
    budget = {"dropout": s.frame_timeout, "delay": s.frame_timeout, "exit": s.frame_timeout,
              "killed": s.frame_timeout, "frozen": (FROZEN_FRAMES - 1) * period,
              "stale": period}.get(kind, 0.0)  # stale: the first repeated frame is due one period after the onset
    return budget + period


def main() -> None:
    from pamarm import _jit  # noqa: F401 (numba before forking the load)
    from pamarm.io.config import load_rig
    from pamarm.runtime.safety import hazard_budget

    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--at", type=float, default=1.0, help="fault onset [s after the step]")
    ap.add_argument("--load", type=int, default=0, help="CPU-bound processes to add")
    ap.add_argument("--faults", default=",".join(FAULTS))
    ap.add_argument("--realtime", action="store_true", help="SCHED_FIFO for the loop and the simulated rig")
    a = ap.parse_args()
    rig = load_rig().replace(sim={"duration": a.at + 1.0})
    period = rig.controller.sample_period
    hogs = [multiprocessing.Process(target=burn, daemon=True) for _ in range(a.load)]
    for h in hogs:
        h.start()
    scheduling = "normal scheduling"
    if a.realtime:
        from pamarm.runtime.loop import request_realtime

        refused = request_realtime()
        scheduling = f"real-time scheduling refused ({refused})" if refused else "SCHED_FIFO"
    rows: dict[str, list] = {}
    try:
        print(f"1 kHz, default watchdog (frame timeout {rig.safety.frame_timeout * 1e3:g} ms, hazard budget "
              f"{hazard_budget(rig).budget * 1e3:.1f} ms; frozen: frozen_frames {FROZEN_FRAMES}), {a.load} CPU-bound processes "
              f"added, {scheduling}, load average {os.getloadavg()[0]:.1f}", flush=True)
        for kind in a.faults.split(","):
            for i in range(a.repeats):
                report, onset = one(rig, kind, a.at)
                early = report.safe_state is None or (report.safe_state_at_s is not None
                                                      and report.safe_state_at_s < onset - 1e-9)
                latency = None if early or report.safe_state_at_s is None else report.safe_state_at_s - onset
                rows.setdefault(kind, []).append((latency, report.safe_state, report.safe_state_latency_us))
                print(f"{kind} {i + 1}: onset {onset:.3f} s, safe command {report.safe_state_at_s} s"
                      f"{f' ({latency * 1e3:.1f} ms after the onset)' if latency is not None else ' (BEFORE the onset)'}"
                      f", {report.safe_state_latency_us} us after the detection: {report.safe_state}", flush=True)
                time.sleep(0.2)
    finally:
        for h in hogs:
            h.terminate()
        for h in hogs:
            h.join()
    hazard = hazard_budget(rig).budget + period
    print(f"\nhazard budget + one period: {hazard * 1e3:.1f} ms")
    print("| fault | reason | onset to safe command, median / max [ms] | the watchdog's deadline + one period [ms] | "
          "within it | within the hazard budget + one period | detection to command, max [us] | "
          "runs tripped before the onset |")
    print("|---|---|---|---|---|---|---|---|")
    for kind, runs in rows.items():
        lat = [r[0] for r in runs if r[0] is not None]
        before = sum(r[0] is None for r in runs)
        reason = next((r[1] for r in runs if r[0] is not None), runs[0][1]) or ""
        reason = reason.split(":")[0] if kind not in ("killed", "exit") else "lost transport: the rig process died"
        limit = allowed(rig, kind)
        ok = all(x <= limit for x in lat)
        det = max(r[2] for r in runs if r[2] is not None)
        shown = f"{statistics.median(lat) * 1e3:.1f} / {max(lat) * 1e3:.1f}" if lat else "-"
        in_hazard = bool(lat) and max(lat) <= hazard
        print(f"| {kind} | {reason} | {shown} | {limit * 1e3:.0f} | {'yes' if ok and lat else 'NO'} | "
              f"{'yes' if in_hazard else 'NO'} | {det:.0f} | {before} |")


if __name__ == "__main__":
    main()
