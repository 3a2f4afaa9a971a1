"""Time `pamarm identify` on its full-size case: the default five parameters fitted from three 6 s
logs of the paper's rig (each parameter moved by 15-40 % from the rig's value, sensor noise added,
the angle quantised to a 14-bit encoder), from the rig's values, with the default settings (four
starts, staged). The target is under two minutes on the 2-core machine.

The baseline, measured in the same run, is the same fit with the Jacobian's columns replayed on
one thread (``--workers 1``): the ratio is what the parallel columns buy. The number of
simulations (replays of one log) is printed with each, and how far each estimate is from the
truth, and whether the truth lies in its 95 % interval.

    .venv/bin/python benchmarks/identify_fit.py [--no-baseline] [--json]
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

TRUE = {"pneumatics.sonic_conductance": 4e-9 * 1.3, "pneumatics.valve_time_constant": 0.02 * 0.8,
        "pneumatics.valve_dead_time": 0.036, "arm.joint_damping": 0.01 * 1.35, "brake.coil_time_constant": 0.015}
TASKS = [("energy", 60.0, 0.0), ("constant", 45.0, 5.0), ("energy", 75.0, 9.6)]
DURATION = 6.0


def make_logs(folder: str) -> list[str]:
    import pamarm
    from pamarm.study import identify as I

    paths = []
    for i, (law, target, load) in enumerate(TASKS):
        rig = I.with_values(pamarm.load_rig(duration_s=DURATION), TRUE)
        rig = rig.replace(task={"target": math.radians(target), "load": load},
                          controller={"law": law, "constant_torque": 0.3})
        path = os.path.join(folder, f"log{i}")
        I.synthetic_log(rig, path, seed=i)
        paths.append(path)
    return paths


def fit(logs: list[str], out: str, workers: int | None) -> tuple[float, dict]:
    argv = [sys.executable, "-m", "pamarm.cli", "identify", *logs, "--rig", "tomori2013", "--out", out, "--overwrite",
            "--quiet", "--json", "--no-plot"]
    if workers is not None:
        argv += ["--workers", str(workers)]
    start = time.perf_counter()
    done = subprocess.run(argv, check=True, capture_output=True, text=True)
    return time.perf_counter() - start, json.loads(done.stdout)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--no-baseline", action="store_true", help="skip the one-thread baseline")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = p.parse_args()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    with tempfile.TemporaryDirectory() as tmp:
        logs = make_logs(tmp)
        fit(logs[:1], os.path.join(tmp, "warm"), None)  # load the compiled kernels once (not timed)
        seconds, obj = fit(logs, os.path.join(tmp, "fit"), None)
        base_s, base = (None, None) if args.no_baseline else fit(logs, os.path.join(tmp, "serial"), 1)
    figures = {"seconds": round(seconds, 2), "simulations": obj["simulations"], "cores": cores,
               "fit_seconds_inside": obj["seconds"], "status": obj["status"],
               "baseline_one_thread_seconds": None if base_s is None else round(base_s, 2),
               "baseline_simulations": None if base is None else base["simulations"],
               "speedup_vs_one_thread": None if base_s is None else round(base_s / seconds, 2),
               "estimates": {k: {"error_pct": round(100 * (e["value"] / TRUE[k] - 1), 3),
                                 "truth_in_ci95": e["ci95"][0] <= TRUE[k] <= e["ci95"][1],
                                 "identifiable": e["identifiable"]} for k, e in obj["estimates"].items()}}
    if args.json:
        print(json.dumps(figures))
        return
    print(f"pamarm identify, 5 parameters from 3 logs of {DURATION:g} s on {cores} cores: {seconds:.1f} s, "
          f"{obj['simulations']} simulations, status {obj['status']} (target: under 120 s)")
    if base_s is not None:
        print(f"baseline, Jacobian columns on one thread: {base_s:.1f} s, {base['simulations']} simulations; "
              f"ratio {base_s / seconds:.2f}")
    for k, e in figures["estimates"].items():
        print(f"  {k:32s} error {e['error_pct']:+.3f} %  truth in ci95: {e['truth_in_ci95']}  "
              f"identifiable: {e['identifiable']}")


if __name__ == "__main__":
    main()
