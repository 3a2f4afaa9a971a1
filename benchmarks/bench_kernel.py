"""Warm time of one 6 s paper-case run in the compiled kernel (no set-up, no metrics).

    python benchmarks/bench_kernel.py [--repeat N]

Prints the best and the median of N runs in ms, and ns per fixed step.
"""

import argparse
import statistics
import time

from pamarm.io.config import load_rig
from pamarm.sim.engine import Setup


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=50)
    args = ap.parse_args()
    setup = Setup(load_rig())
    _, _, steps, out = setup.run_kernel()  # compile or load the cached kernel
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        setup.run_kernel(out)
        times.append(time.perf_counter() - t0)
    best, median = min(times), statistics.median(times)
    print(f"kernel: best {best * 1e3:.3f} ms, median {median * 1e3:.3f} ms over {args.repeat} runs; "
          f"{steps} steps, {best / steps * 1e9:.1f} ns/step (best)")


if __name__ == "__main__":
    main()
