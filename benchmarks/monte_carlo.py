"""Monte Carlo sweeps of 1,000 and 10,000 cases on all cores: wall time, CPU time, runs per second
and peak memory (is memory flat in the number of cases?).

    python benchmarks/monte_carlo.py [--cases 1000 10000] [--workers N]

Each sweep runs as its own ``pamarm sweep`` process (four rig keys by Latin hypercube, the same
design as ``pamarm bench``) into a temporary folder. Peak memory is the sum of the peak resident
sets of the sweep process and of each worker (an upper bound: forked workers share pages).
"""

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pamarm.commands.bench import SWEEP_SAMPLES


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--workers", type=int)
    ap.add_argument("--executor", choices=("processes", "threads"), default="processes")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="pamarm-mc-") as tmp:
        for n in args.cases:
            cmd = [sys.executable, "-m", "pamarm.cli", "sweep", "--n", str(n), "--seed", "0", "--quiet", "--json",
                   "--out", str(Path(tmp) / f"mc{n}")]
            for s in SWEEP_SAMPLES:
                cmd += ["--sample", s]
            cmd += ["--executor", args.executor]
            if args.workers:
                cmd += ["--workers", str(args.workers)]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
            wall = time.perf_counter() - t0
            r = json.loads(proc.stdout)
            rows.append(r)
            print(f"{n:6d} cases: process {wall:6.2f} s, sweep {r['seconds']:6.2f} s, {r['runs_per_s']:7.1f} runs/s "
                  f"({r['steady_runs_per_s']:.1f} once every worker is busy), "
                  f"CPU {r['cpu_s']:6.2f} s ({r['cpu_s'] / n * 1e3:.2f} ms/case), peak {r['peak_mb']:.0f} MB, "
                  f"{r['workers']} workers, {r['ok']} ok, workers busy {100 * r['utilization']:.0f} % of the time")
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
