"""Warm time of one 6 s paper-case run in the compiled kernel (no set-up), for the default scheme
and, as the baseline measured in the same run, the first-order scheme at its old default step.

    python benchmarks/bench_kernel.py [--repeat N] [--rounds R]

The two are timed in turns (R rounds of N runs each), so that the machine's load falls on both;
prints the best and the median of each in ms, ns per fixed step and the ratio of the bests.
"""

import argparse
import statistics
import time

from pamarm.io.config import load_rig
from pamarm.sim.setup import Setup

CASES = {"midpoint, dt 1 ms (default)": {}, "euler, dt 0.2 ms (default before 0.2)": {"scheme": "euler", "dt": 2e-4}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    rig = load_rig()
    setups = {name: Setup(rig.replace(sim=sim) if sim else rig) for name, sim in CASES.items()}
    outs = {name: s.output() for name, s in setups.items()}
    steps = {name: s.run_kernel(outs[name])[2] for name, s in setups.items()}  # compile or load the kernel
    times: dict[str, list[float]] = {name: [] for name in CASES}
    for _ in range(args.rounds):
        for name, setup in setups.items():
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                setup.run_kernel(outs[name])
                times[name].append(time.perf_counter() - t0)
    best = {}
    for name, ts in times.items():
        best[name] = min(ts)
        print(f"{name}: best {best[name] * 1e3:.3f} ms, median {statistics.median(ts) * 1e3:.3f} ms over {len(ts)} "
              f"runs; {steps[name]} steps, {best[name] / steps[name] * 1e9:.1f} ns/step (best)")
    new, old = (best[name] for name in CASES)
    print(f"default against the old default: {old / new:.2f}x faster")


if __name__ == "__main__":
    main()
