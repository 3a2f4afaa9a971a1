"""A sweep's cases in one process: the batch path of ``pamarm sweep`` against the same cases run
one by one, and the kernel alone, timed in turns (CPU time per case, which a loaded machine
inflates less than wall time).

    python benchmarks/bench_batch.py [--cases 1000] [--rounds 3] [--json]

The cases are those of ``pamarm bench``'s sweep (four rig keys by Latin hypercube). "one by one"
is what a sweep did before the batch kernel: for each case, the case's rig, its
:class:`~pamarm.sim.setup.Setup` and one call into the kernel (:func:`pamarm.sim.engine.run`).
"batch" is :func:`pamarm.study.sweep.run_cases`: the same rigs and set-ups, then one compiled
call for all of them. "kernel" is one call into the kernel a case, on set-ups built beforehand.
"""

import argparse
import json
import time

import numpy as np

from pamarm.commands.bench import SWEEP_SAMPLES
from pamarm.io.config import load_rig
from pamarm.sim import signals as S
from pamarm.sim.engine import run
from pamarm.sim.setup import Setup
from pamarm.study import sweep as W


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rig = load_rig()
    spec = W.build_spec(rig, samples=[W.parse_sample(s) for s in SWEEP_SAMPLES], n=args.cases, seed=0)
    keys, cases = spec.keys, spec.cases
    W.run_cases(rig, keys, cases[:2])  # load the compiled kernels
    empty = np.empty((0, S.N_SIGNALS))

    def one_by_one():
        for values in cases:
            run(W.case_rig(rig, W._changes(keys, values)), out=empty)

    def batch():
        W.run_cases(rig, keys, cases)

    setups = [Setup(W.case_rig(rig, W._changes(keys, v))) for v in cases]
    out = setups[0].output(record=False)

    def kernel():
        for s in setups:
            s.run_kernel(out)

    best = {"one_by_one": np.inf, "batch": np.inf, "kernel": np.inf}
    for _ in range(args.rounds):
        for name, fn in (("one_by_one", one_by_one), ("batch", batch), ("kernel", kernel)):
            t0 = time.process_time()
            fn()
            best[name] = min(best[name], (time.process_time() - t0) / len(cases) * 1e3)
    result = {f"{k}_cpu_ms_per_case": v for k, v in best.items()}
    result["speedup_batch_vs_one_by_one"] = best["one_by_one"] / best["batch"]
    result["cases"] = len(cases)
    if args.json:
        print(json.dumps(result))
        return
    print(f"{len(cases)} cases, best of {args.rounds} rounds, CPU time per case:")
    print(f"  one by one (rig, set-up, one kernel call each): {best['one_by_one']:.3f} ms")
    print(f"  batch (rig, set-up each, one compiled call):    {best['batch']:.3f} ms "
          f"({result['speedup_batch_vs_one_by_one']:.2f}x)")
    print(f"  the kernel alone:                               {best['kernel']:.3f} ms")


if __name__ == "__main__":
    main()
