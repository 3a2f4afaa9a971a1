"""``pamarm sweep``: grid and random parameter studies into one Parquet table."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pamarm.commands.common import (add_cost_option, add_output_options, add_parallel_options, add_report_options,
                                   add_rig_options, integer, prepare, progress_for, rig_from_args)

MAX_CASES = 10_000_000
MAX_SEED = 2**63 - 1
TABLE = "sweep.parquet"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "sweep", help="run a grid or random parameter study into a Parquet table",
        description="Run many step responses over a grid (--param) and/or a random design (--sample, --n) of any "
                    "rig keys, on all local cores (or a Dask cluster with --scheduler), into OUT/sweep.parquet. A key "
                    "is in SI (task.load, controller.dissipation_section) or in the unit its suffix names "
                    "(controller.dissipation_section_deg, or the task options theta_alpha_deg, target_deg, "
                    "stiffness_nm_per_deg, load_n, duration_s). One row per case: the varied values (columns named "
                    "with their unit), every metric, the status and the message of a failed case. Interrupted "
                    "sweeps resume when started again with the same arguments.")
    add_rig_options(p)
    p.add_argument("--param", action="append", default=[], metavar="KEY=START:STOP:STEP|KEY=v1,v2,...",
                   help="grid axis over a rig key, in the key's unit (SI, or its suffix's), STOP included, e.g. "
                        "theta_alpha_deg=10:40:10 or controller.law=none,energy (repeatable: the grid is the product)")
    p.add_argument("--sample", action="append", default=[], metavar="KEY=LO:HI",
                   help="draw a rig key uniformly in [LO, HI], in the key's unit, under --design (repeatable; needs --n)")
    p.add_argument("--n", type=integer(1, MAX_CASES), metavar="N", help="number of sampled cases (with --sample)")
    p.add_argument("--seed", type=integer(0, MAX_SEED), default=0, metavar="N",
                   help="seed of the random design (default 0)")
    p.add_argument("--design", choices=("lhs", "sobol"), default="lhs",
                   help="random design: Latin hypercube or scrambled Sobol (scipy.stats.qmc) (default lhs)")
    add_output_options(p, f"{TABLE} (finished chunks wait in {TABLE}.parts/ until the sweep is complete)",
                       required=True)
    add_parallel_options(p)
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask distributed scheduler")
    p.add_argument("--chunk-size", type=integer(1, MAX_CASES), metavar="N",
                   help="cases per task (default: about 100 tasks)")
    p.add_argument("--series", action="append", default=[], metavar="SIGNAL",
                   help="also keep this signal per case (SI, decimated by --series-every), e.g. theta (repeatable)")
    p.add_argument("--series-every", type=integer(1, 10**9), default=10, metavar="N",
                   help="keep every N-th control sample of --series signals (default 10)")
    add_report_options(p, "the summary")
    add_cost_option(p)
    p.set_defaults(func=run)


def table_path(out: str) -> Path:
    """The table of ``--out DIR``; a name ending in .parquet is refused, since --out is a folder in
    every command."""
    from pamarm._text import printable
    from pamarm.io.output import OutputError

    p = Path(out)
    if p.suffix.lower() == ".parquet" and not p.is_dir():
        raise OutputError(f"--out {printable(out, 200)}: --out is the folder the sweep writes {TABLE} into; give a "
                          f"folder, e.g. --out {printable(str(p.with_suffix('')), 200)}")
    if p.exists() and not p.is_dir():
        raise OutputError(f"--out {printable(out, 200)}: exists and is not a folder (--out is the folder the sweep "
                          f"writes {TABLE} into)")
    return p / TABLE


class _Terminated(KeyboardInterrupt):
    """SIGTERM: stop as for Ctrl-C (the pool stops, the finished chunks are kept)."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def run(args) -> int:
    import signal

    from pamarm.study import sweep as W

    rig = rig_from_args(args)
    grid = [W.parse_param(t) for t in args.param]
    samples = [W.parse_sample(t) for t in args.sample]
    series = [s.strip() for item in args.series for s in item.split(",") if s.strip()]
    spec = W.build_spec(rig, grid, samples, n=args.n, seed=args.seed, design=args.design, chunk_size=args.chunk_size,
                        series=series, series_every=args.series_every)
    out = table_path(args.out)
    if args.workers is not None and not args.scheduler and args.workers > W.default_workers():
        sys.stderr.write(f"pamarm: --workers {args.workers} is more than the {W.default_workers()} usable cores; "
                         f"using {W.default_workers()}\n")
    progress = progress_for(args, "sweep")
    if not args.scheduler:
        prepare(args, rig, batch=True)  # forked workers inherit the loaded kernels
    # The handler stays until the report is written: a SIGTERM that lands after the table is whole
    # still ends in 143 and one line, never in the default death by signal.
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    report = None
    try:
        report = W.run_sweep(spec, out, workers=args.workers, executor=args.executor, scheduler=args.scheduler,
                             overwrite=args.overwrite, allow_large=args.allow_large, progress=progress)
        progress.close()
        _write_report(args, report)
        return _status(report, out)
    except KeyboardInterrupt as exc:
        progress.close()
        parts = W.parts_dir(out)
        if report is not None:
            kept = f"the sweep had finished: its table {out} is whole"
        elif parts.exists():
            kept = f"the finished cases are kept in {parts}: run the same command again to resume"
        else:
            kept = "nothing was kept"
        sys.stderr.write(f"pamarm: {'terminated' if isinstance(exc, _Terminated) else 'interrupted'}; {kept}\n")
        return 143 if isinstance(exc, _Terminated) else 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        progress.close()


def _workers_text(n: int, executor: str) -> str:
    """``2 worker processes``, ``1 worker thread``, ``3 Dask workers``."""
    noun = {"processes": "worker process", "threads": "worker thread"}.get(executor, "Dask worker")
    return f"{n} {noun}" + ("" if n == 1 else "es" if noun.endswith("process") else "s")


def _write_report(args, report) -> None:
    if args.json:
        sys.stdout.write(json.dumps(report.as_dict()) + "\n")
    else:
        failed = ", ".join(f"{n} {s}" for s, n in sorted(report.status_counts.items()) if s != "ok")
        sys.stdout.write(
            f"sweep: {report.cases} cases, {report.ok} ok" + (f", failed: {failed}" if failed else "")
            + (f" ({report.resumed_cases} done before)" if report.resumed_cases else "")
            + f"; {report.computed_cases} computed in {report.seconds:.2f} s ({report.runs_per_s:.1f} runs/s, "
            f"{_workers_text(report.workers, report.executor)}"
            + (f", busy {100 * report.utilization:.0f} % of the time" if report.utilization else "")
            + f"); wrote {report.out}\n")


def _status(report, out: Path) -> int:
    """0 if any case ran; 2 if every case is invalid (bad input: one line naming the first case's
    problem; the table is kept for the rest); 1 if no case ran to the end."""
    if report.ok or not report.cases:
        return 0
    import pyarrow.parquet as pq

    from pamarm._text import printable

    table = pq.read_table(out, columns=["status", "message"])
    if report.status_counts.get("invalid", 0) == report.cases:
        sys.stderr.write(f"pamarm: error: every case of the sweep is invalid ({report.cases} cases; the table "
                         f"{out} has each message); the first: {printable(table.column('message')[0].as_py(), 400)}\n")
        return 2
    sys.stderr.write(f"pamarm: sweep failed: no case of {report.cases} ran to the end; the first: "
                     f"{printable(table.column('message')[0].as_py(), 400)}\n")
    return 1
