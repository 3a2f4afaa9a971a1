"""The kernel of this tree and of another commit, timed at the same time, one process on each core.

    python benchmarks/paired.py BASE [--rounds 4] [--batches 40] [--runs 20] [--record] [--law LAW]

A shared machine's speed drifts by a third within the hour, more than most changes to the kernel
move it; two versions timed one after the other compare the machine's moments as much as the code.
Here both run at once, each pinned to its own core, the cores swapped every round, so a slow spell
falls on both. Each process times ``--batches`` batches of ``--runs`` warm kernel runs of the
paper case (the default rig) and reports the best and the median batch; the ratio of base to this
tree is printed for both (above 1: this tree is faster), and so is the median over the rounds of
each round's ratio of the two medians (the two processes of a round ran at the same time). BASE is
any git revision; its ``src`` is exported into a temporary folder and compiled into its own numba
cache first (this takes a minute or two), as is this tree's.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

TIMER = r"""
import json, sys, time
from pamarm.io.config import load_rig
from pamarm.sim.setup import Setup
batches, runs, record, law = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "1", sys.argv[4] or None
s = Setup(load_rig(), law)
out = s.output(record=record)
s.run_kernel(out)
times = []
for _ in range(batches):
    t0 = time.perf_counter()
    for _ in range(runs):
        s.run_kernel(out)
    times.append((time.perf_counter() - t0) / runs)
r = s.run_kernel(out)
print(json.dumps({"times": times, "speed_integral_rad": r[4].speed_integral_rad}))
"""


def export(rev: str, into: Path) -> Path:
    """``src`` of revision ``rev`` of this repository, unpacked under ``into``."""
    into.mkdir(parents=True, exist_ok=True)
    archive = into / "src.tar"
    with open(archive, "wb") as fh:
        done = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "src"], stdout=fh, stderr=subprocess.PIPE,
                              text=True)
    if done.returncode != 0:
        raise SystemExit(f"paired.py: cannot export {rev!r} from this repository: {done.stderr.strip() or 'git failed'}")
    with tarfile.open(archive) as tar:
        try:
            tar.extractall(into, filter="data")
        except TypeError:  # Python before 3.11.4 has no extraction filters (the archive is this repository's own)
            tar.extractall(into)
    return into / "src"


def launch(src: Path, cache: Path, core: int | None, args) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(src), NUMBA_CACHE_DIR=str(cache))

    def pin():
        if core is not None:
            os.sched_setaffinity(0, {core})

    return subprocess.Popen([sys.executable, "-c", TIMER, str(args.batches), str(args.runs),
                             "1" if args.record else "0", args.law or ""],
                            env=env, stdout=subprocess.PIPE, text=True, preexec_fn=pin)


def result(proc: subprocess.Popen) -> dict:
    out, _ = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"a timing process failed (exit {proc.returncode})")
    return json.loads(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", help="git revision to compare this tree with (e.g. HEAD~1, main)")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--batches", type=int, default=40)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--record", action="store_true", help="record every signal (as simulate() does)")
    ap.add_argument("--law", help="brake law (default: the rig's)")
    args = ap.parse_args()
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    with tempfile.TemporaryDirectory(prefix="pamarm-paired-") as tmp:
        tmp = Path(tmp)
        trees = {"base": export(args.base, tmp / "base"), "this": ROOT / "src"}
        caches = {name: tmp / f"cache-{name}" for name in trees}
        for name in trees:  # compile each into its own cache, one at a time
            warm = argparse.Namespace(**{**vars(args), "batches": 1, "runs": 1})
            result(launch(trees[name], caches[name], None, warm))
        times: dict[str, list[float]] = {name: [] for name in trees}
        round_ratios = []  # base / this of each round's median batches, both timed at once
        j_v = {}
        for r in range(args.rounds):
            if len(cores) >= 2:
                order = ("base", "this") if r % 2 == 0 else ("this", "base")
                procs = {name: launch(trees[name], caches[name], cores[i], args) for i, name in enumerate(order)}
                done = {name: result(p) for name, p in procs.items()}
            else:  # one core: in turns
                done = {name: result(launch(trees[name], caches[name], None, args)) for name in trees}
            for name, d in done.items():
                times[name] += d["times"]
                j_v[name] = d["speed_integral_rad"]
            round_ratios.append(statistics.median(done["base"]["times"]) / statistics.median(done["this"]["times"]))
        best = {n: min(t) for n, t in times.items()}
        median = {n: statistics.median(t) for n, t in times.items()}
        for name in trees:
            label = args.base if name == "base" else "this tree"
            print(f"{label}: best {best[name] * 1e3:.3f} ms, median {median[name] * 1e3:.3f} ms a run over "
                  f"{len(times[name])} batches of {args.runs}; J_v {j_v[name]:.10f} rad")
        print(f"ratio {args.base} / this tree: best {best['base'] / best['this']:.3f}, "
              f"median {median['base'] / median['this']:.3f} "
              f"({'at the same time, one core each' if len(cores) >= 2 else 'in turns, one core'})")
        # a slow spell falls on both processes of a round, so each round's ratio is a fair one
        print(f"ratio of each round's medians: median {statistics.median(round_ratios):.3f}, "
              f"from {min(round_ratios):.3f} to {max(round_ratios):.3f} over {len(round_ratios)} rounds")


if __name__ == "__main__":
    main()
