"""``pamarm sweep``: grid and random parameter studies into one Parquet table."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pamarm.commands.common import add_rig_options, rig_from_args


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep", help="run a grid or random parameter study into a Parquet table",
        description="Run many step responses over a grid (--param) and/or a random design (--sample, --n) of any "
                    "rig keys, in SI units, on all local cores (or a Dask cluster with --scheduler). One row per "
                    "case: the varied values, every metric, the status and the message of a failed case. "
                    "Interrupted sweeps resume when started again with the same arguments.")
    add_rig_options(p)
    p.add_argument("--param", action="append", default=[], metavar="KEY=START:STOP:STEP|KEY=v1,v2,...",
                   help="grid axis over a rig key in SI, STOP included, e.g. brake.coil_time_constant=0.005:0.03:0.005 "
                        "or controller.law=none,energy (repeatable: the grid is the product)")
    p.add_argument("--sample", action="append", default=[], metavar="KEY=LO:HI",
                   help="draw a rig key uniformly in [LO, HI] (SI) under --design (repeatable; needs --n)")
    p.add_argument("--n", type=int, metavar="N", help="number of sampled cases (with --sample)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the random design (default 0)")
    p.add_argument("--design", choices=("lhs", "sobol"), default="lhs",
                   help="random design: Latin hypercube or scrambled Sobol (scipy.stats.qmc; default lhs)")
    p.add_argument("--out", required=True, metavar="FILE.parquet", help="output table (Parquet)")
    p.add_argument("--workers", type=int, metavar="N", help="local workers (default: all usable cores)")
    p.add_argument("--executor", choices=("processes", "threads"), default="processes",
                   help="local workers are processes (default) or threads around the GIL-free kernel")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask distributed scheduler")
    p.add_argument("--chunk-size", type=int, metavar="N", help="cases per task (default: about 100 tasks)")
    p.add_argument("--series", action="append", default=[], metavar="SIGNAL",
                   help="also keep this signal per case (SI, decimated by --series-every), e.g. theta (repeatable)")
    p.add_argument("--series-every", type=int, default=10, metavar="K",
                   help="keep every K-th control sample of --series signals (default 10)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing table or unfinished sweep at --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.set_defaults(func=run)


class _Progress:
    """A tqdm bar on stderr with the rate and ETA of the cases computed in this run."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = None

    def __call__(self, done: int, total: int, resumed: int) -> None:
        if self.quiet:
            return
        if self.bar is None:
            import tqdm

            tqdm.tqdm.monitor_interval = 0  # no monitor thread (worker processes are forked)
            self.bar = tqdm.tqdm(total=total, initial=done, unit="run", file=sys.stderr, dynamic_ncols=True,
                                 mininterval=0.25, desc="sweep", smoothing=0.1)
            if resumed:
                self.bar.write(f"pamarm: resuming: {resumed} of {total} cases already done", file=sys.stderr)
            return
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _load_kernel(rig) -> None:
    """Compile (or load) the kernel in this process, once, before the workers fork: they inherit
    it instead of each loading or compiling it."""
    from pamarm.params import PamarmError
    from pamarm.sim.setup import Setup

    try:
        setup = Setup(rig.replace(sim={"duration": rig.controller.sample_period}))
    except PamarmError:  # the base case itself may not be realisable; the cases say so themselves
        return
    setup.run_kernel(setup.output(record=False))


def run(args) -> int:
    from pamarm.study import sweep as W

    rig = rig_from_args(args)
    grid = [W.parse_param(t) for t in args.param]
    samples = [W.parse_sample(t) for t in args.sample]
    series = [s.strip() for item in args.series for s in item.split(",") if s.strip()]
    spec = W.build_spec(rig, grid, samples, n=args.n, seed=args.seed, design=args.design, chunk_size=args.chunk_size,
                        series=series, series_every=args.series_every)
    if not args.scheduler:
        _load_kernel(rig)
    progress = _Progress(args.quiet)
    try:
        report = W.run_sweep(spec, args.out, workers=args.workers, executor=args.executor, scheduler=args.scheduler,
                             overwrite=args.overwrite, progress=progress)
    except KeyboardInterrupt:
        progress.close()
        sys.stderr.write(f"pamarm: interrupted; the finished cases are kept in {W.parts_dir(Path(args.out))}: "
                         f"run the same command again to resume\n")
        return 130
    finally:
        progress.close()
    if args.json:
        sys.stdout.write(json.dumps(report.as_dict()) + "\n")
    else:
        failed = ", ".join(f"{n} {s}" for s, n in sorted(report.status_counts.items()) if s != "ok")
        sys.stdout.write(
            f"sweep: {report.cases} cases, {report.ok} ok" + (f", failed: {failed}" if failed else "")
            + (f" ({report.resumed_cases} done before)" if report.resumed_cases else "")
            + f"; {report.computed_cases} computed in {report.seconds:.2f} s ({report.runs_per_s:.1f} runs/s, "
            f"{report.workers} {report.executor} workers); wrote {report.out}\n")
    return 0
