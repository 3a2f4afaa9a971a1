"""Instructions the compiled kernel executes a control sample, this tree against another commit,
counted by valgrind: a figure that does not drift with the machine.

    python benchmarks/instructions.py BASE [--runs 5] [--record] [--law LAW]

A shared machine's speed drifts by a third within the hour and by half between days, so timings
compare versions only when taken at the same time (``benchmarks/paired.py``), and even then within a
few per cent. The number of instructions a run executes is the same on every run. valgrind's
cachegrind counts every instruction of a process; the kernel's are those in code without a symbol
table (numba's compiled code). Each version is counted over 2 and 2 + ``--runs`` warm runs of the
paper case (the default rig); the difference over ``--runs`` runs of n_periods + 1 control samples
is the kernel's count a sample, the loop and the scoring at the end alike.

valgrind emulates a processor without AVX-512, so numba compiles both versions for the processor
valgrind reports (LLVM's name for it and its features, into a numba cache of their own): the counts
are of that machine code, close to but not the same as the code numba builds for this machine
(fewer vector registers: more values kept on the stack). Instructions are not time, a change that
shortens a chain of dependent operations can gain time at the same count, but a change that
removes instructions gains without the noise. BASE is any git revision (exported as
``benchmarks/paired.py`` does). Needs valgrind (Debian: ``apt-get install valgrind``); about two
minutes, both versions counted at the same time.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

COUNTER = r"""
import json, sys
from pamarm.io.config import load_rig
from pamarm.sim.setup import Setup
runs, record, law = int(sys.argv[1]), sys.argv[2] == "1", sys.argv[3] or None
s = Setup(load_rig(), law)
out = s.output(record=record)
for _ in range(runs):
    r = s.run_kernel(out)
print(json.dumps({"samples": s.n_periods + 1, "speed_integral_rad": r[4].speed_integral_rad}))
"""

HOST = "import llvmlite.binding as ll; print(ll.get_host_cpu_name()); print(ll.get_host_cpu_features().flatten())"


def _export(rev: str, into: Path) -> Path:
    spec = importlib.util.spec_from_file_location("paired", Path(__file__).with_name("paired.py"))
    paired = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(paired)
    return paired.export(rev, into)


def valgrind_host() -> tuple[str, str]:
    """(processor name, features) as LLVM sees them under valgrind."""
    done = subprocess.run(["valgrind", "-q", sys.executable, "-c", HOST], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"instructions.py: valgrind could not run Python: {done.stderr.strip()[-300:]}")
    name, features = done.stdout.split()[:2]
    return name, features


def unsymbolled(path: Path) -> int:
    """The instructions counted in code without symbols (cg_annotate's ``???:???`` line)."""
    done = subprocess.run(["cg_annotate", str(path)], capture_output=True, text=True, check=True)
    for line in done.stdout.splitlines():
        if line.rstrip().endswith("???:???"):
            return int(line.split()[0].replace(",", ""))
    return 0


def count(src: Path, work: Path, host: tuple[str, str], args) -> dict:
    """Kernel instructions a control sample of the ``src`` tree."""
    work.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(src), NUMBA_CACHE_DIR=str(work / "numba"), NUMBA_CPU_NAME=host[0],
               NUMBA_CPU_FEATURES=host[1], OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    script = work / "counter.py"  # a file, not -c: valgrind's output file keeps the command on one line
    script.write_text(COUNTER)
    base = [sys.executable, str(script)]
    rest = ["1" if args.record else "0", args.law or ""]
    warm = subprocess.run([*base, "1", *rest], env=env, capture_output=True, text=True)  # compiles, natively
    if warm.returncode != 0:
        raise SystemExit(f"instructions.py: {src}: {warm.stderr.strip()[-500:]}")
    totals, info = {}, {}
    for runs in (2, 2 + args.runs):
        out = work / f"cachegrind.{runs}"
        done = subprocess.run(["valgrind", "--tool=cachegrind", "--cache-sim=no", f"--cachegrind-out-file={out}",
                               *base, str(runs), *rest], env=env, capture_output=True, text=True)
        if done.returncode != 0:
            raise SystemExit(f"instructions.py: valgrind failed on {src}: {done.stderr.strip()[-500:]}")
        totals[runs] = unsymbolled(out)
        info = json.loads(done.stdout.strip().splitlines()[-1])
    per_sample = (totals[2 + args.runs] - totals[2]) / args.runs / info["samples"]
    return {"instructions_per_sample": per_sample, **info}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", help="git revision to compare with (for example HEAD~1)")
    ap.add_argument("--runs", type=int, default=5, help="kernel runs counted beyond the first two (default 5)")
    ap.add_argument("--record", action="store_true", help="record every row (as simulate() does), not only the metrics")
    ap.add_argument("--law", help="brake law (default: the rig's)")
    args = ap.parse_args()
    if args.runs < 1:
        ap.error(f"--runs {args.runs}: expected at least 1")
    for tool in ("valgrind", "cg_annotate"):
        if shutil.which(tool) is None:
            raise SystemExit(f"instructions.py: needs {tool} (Debian: apt-get install valgrind)")
    host = valgrind_host()
    with tempfile.TemporaryDirectory(prefix="pamarm-instructions-") as tmp:
        tmp = Path(tmp)
        base_src = _export(args.base, tmp / "base")
        with ThreadPoolExecutor(2) as pool:
            jobs = {label: pool.submit(count, src, tmp / f"work-{label}", host, args)
                    for label, src in (("base", base_src), ("this", ROOT / "src"))}
            found = {label: job.result() for label, job in jobs.items()}
    b, t = found["base"], found["this"]
    what = "every row recorded" if args.record else "metrics only"
    print(f"kernel instructions a control sample ({what}, law {args.law or 'of the rig'}, code for {host[0]}):")
    print(f"  base {args.base}: {b['instructions_per_sample']:8.1f}   (J_v {b['speed_integral_rad']:.10f} rad)")
    print(f"  this tree:     {t['instructions_per_sample']:8.1f}   (J_v {t['speed_integral_rad']:.10f} rad)")
    print(f"  ratio base / this: {b['instructions_per_sample'] / t['instructions_per_sample']:.4f} "
          f"(above 1: this tree executes fewer)")
    print(json.dumps({"base": args.base, **{f"{k}_{label}": v for label, r in found.items() for k, v in r.items()}}))


if __name__ == "__main__":
    main()
