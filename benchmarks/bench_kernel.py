"""Warm time of one 6 s paper-case run in the compiled kernel (no set-up), for the default scheme
and, as the baseline measured in the same run, the first-order scheme at its old default step.

    python benchmarks/bench_kernel.py [--repeat N] [--rounds R] [--floor]

The cases are timed in turns (R rounds of N runs each), so that the machine's load falls on all of
them; prints the best and the median of each in ms, ns per fixed step and the ratio of the bests.

``--floor`` adds the cheapest runs the kernel has at the 1 kHz controller, which miss the
accuracy of the default (docs/performance.md): ``euler`` at 1 ms (one step and one evaluation of
the muscles a control sample), with the energy law and with the brake off (no law at all). What
they cost is the control tick and the least a step can cost, a floor under any scheme of one step
a sample: the default's time above it is its second-order step's.
"""

import argparse
import statistics
import time

from pamarm.io.config import load_rig
from pamarm.sim.setup import Setup

#: name: (the rig's ``sim`` changes, the brake law; None: the rig's own)
CASES = {"midpoint, dt 1 ms (default)": ({}, None),
         "euler, dt 0.2 ms (default before 0.2)": ({"scheme": "euler", "dt": 2e-4}, None)}
FLOOR = {"midpoint, dt 1 ms, brake off": ({}, "none"),
         "euler, dt 1 ms (floor)": ({"scheme": "euler", "dt": 1e-3}, None),
         "euler, dt 1 ms, brake off (floor)": ({"scheme": "euler", "dt": 1e-3}, "none")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--floor", action="store_true", help="also time the cheapest runs at 1 kHz (see the docstring)")
    args = ap.parse_args()
    rig = load_rig()
    cases = {**CASES, **(FLOOR if args.floor else {})}
    setups = {name: Setup(rig.replace(sim=sim) if sim else rig, law) for name, (sim, law) in cases.items()}
    outs = {name: s.output() for name, s in setups.items()}
    steps = {name: s.run_kernel(outs[name])[2] for name, s in setups.items()}  # compile or load the kernel
    times: dict[str, list[float]] = {name: [] for name in cases}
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
              f"runs; {steps[name]} steps, {best[name] / steps[name] * 1e9:.1f} ns/step (best); law {setups[name].law}")
    new, old = (best[name] for name in CASES)
    print(f"default against the old default: {old / new:.2f}x faster")
    if args.floor:
        floor = best["euler, dt 1 ms, brake off (floor)"]
        print(f"the floor is {floor / new:.2f} of the default; the 0.5 ms target is {0.5e-3 / new:.2f} of it")


if __name__ == "__main__":
    main()
