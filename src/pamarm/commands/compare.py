"""``pamarm compare``: every brake law over a scenario set, normalised by brake-off runs."""

from __future__ import annotations

import json
import sys

from pamarm.commands.common import add_rig_options, rig_from_args


def add_parser(sub) -> None:
    p = sub.add_parser(
        "compare", help="compare the brake laws over a scenario set",
        description="Run every brake law (each over a sweep of its free parameter) on a scenario set (default: "
                    "the paper's case plus loads 0-15 N x targets 30-90 deg x stiffness 0.05-0.2 N m/deg) and "
                    "report each metric normalised by the brake-off run of the same scenario, with control cost. "
                    "--target, --stiffness and --load change the rig's own case, the first scenario of the default set.")
    add_rig_options(p, controller=False)
    p.add_argument("--scenarios", metavar="FILE",
                   help="TOML file of [[scenario]] tables (name, load_n, target_deg, stiffness_nm_per_deg)")
    p.add_argument("--laws", metavar="LIST", help="comma-separated brake laws (default: all; the paper's is always run)")
    p.add_argument("--no-sweep", action="store_true", help="run each law at the rig's setting only")
    p.add_argument("--out", metavar="DIR",
                   help="write runs.csv, summary.csv, comparison.md, comparison.json, pareto.png, responses.png, driver.png "
                        "and runs.parquet")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    p.add_argument("--no-plot", action="store_true", help="with --out, skip the figures")
    p.set_defaults(func=run)


def progress_printer(label: str, estimate: bool = False):
    """Progress lines on stderr every 10 %; with ``estimate`` the total is an upper bound (runs
    that repeat an earlier one are not run again), so the lines say so and the last one gives the
    count actually run."""
    state = {"next": 0}

    def report(done: int, total: int) -> None:
        pct = 100 * done // max(total, 1)
        if pct >= state["next"] or done == total:
            if estimate and done < total:
                sys.stderr.write(f"{label}: {done} runs of at most {total}\n")
            elif estimate:
                sys.stderr.write(f"{label}: done, {done} runs\n")
            else:
                sys.stderr.write(f"{label}: {done}/{total} runs ({pct} %)\n")
            sys.stderr.flush()
            state["next"] = pct - pct % 10 + 10

    return report


def parse_laws(text: str | None) -> list[str] | None:
    from pamarm.control.registry import LAW_NAMES
    from pamarm.params import ParameterError

    if text is None:
        return None
    laws = [t.strip() for t in text.split(",") if t.strip()]
    for law in laws:
        if law not in LAW_NAMES:
            raise ParameterError(f"--laws {text}: unknown brake law {law!r}; known: {', '.join(LAW_NAMES)}")
    if not laws:
        raise ParameterError(f"--laws {text!r}: name at least one brake law; known: {', '.join(LAW_NAMES)}")
    return laws


def run(args) -> int:
    from pamarm.io.output import atomic_write_text, json_safe, prepare_dir
    from pamarm.study import compare as C
    from pamarm.study import tables as TB
    from pamarm.study.driver import driver_summary
    from pamarm.study.findings import findings
    from pamarm.study.scenarios import load_scenarios

    rig = rig_from_args(args)
    laws = parse_laws(args.laws)
    scenarios = load_scenarios(args.scenarios) if args.scenarios else None
    if args.out:
        out = prepare_dir(args.out, ("runs.csv", "summary.csv", "comparison.md", "comparison.json", "pareto.png",
                                     "responses.png", "driver.png", "runs.parquet"))
    result = C.compare(rig, scenarios, laws, sweep=not args.no_sweep, progress=progress_printer("compare"))
    table = TB.markdown_table(result)
    notes = findings(result)
    document = {
        "command": ["pamarm", *sys.argv[1:]],
        "scenarios": [s.describe() for s in result.scenarios],
        "skipped": result.skipped,
        "reference": {k: v for k, v in result.reference.items()},
        "best": {law: s for law, s in result.best.items()},
        "summary": result.summary,
        "findings": notes,
        "driver": driver_summary(rig),
    }
    document = json_safe(document)
    if args.out:
        h, rows = TB.runs_table(result)
        atomic_write_text(out / "runs.csv", TB.csv_text(h, rows))
        _parquet(out / "runs.parquet", h, rows)
        h, rows = TB.summary_table(result)
        atomic_write_text(out / "summary.csv", TB.csv_text(h, rows))
        md = ["# Brake laws compared", "",
              f"{len(result.scenarios)} scenarios; every metric divided by the brake-off run of the same scenario; "
              "each law at the setting of its sweep with the lowest J_v/off + J_e/off (the paper's reference last).",
              "", table, *[f"- {n}" for n in notes], ""]
        atomic_write_text(out / "comparison.md", "\n".join(md))
        atomic_write_text(out / "comparison.json", json.dumps(document, indent=2) + "\n")
        if not args.no_plot:
            from pamarm.plotting import save_figure
            from pamarm.study.comparison_figures import pareto_figure, response_panels
            from pamarm.study.driver import driver_figure

            save_figure(pareto_figure(result), out / "pareto.png")
            save_figure(response_panels(rig, result), out / "responses.png")
            save_figure(driver_figure(rig), out / "driver.png")
    if args.json:
        sys.stdout.write(json.dumps(document) + "\n")
    else:
        sys.stdout.write(table + "\n" + "\n".join(notes) + "\n")
    return 0


def _parquet(path, header, rows) -> None:
    """Write the runs as Parquet (pyarrow is a dependency)."""
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    from pamarm.io.output import atomic_write_bytes

    columns = {name: [row[i] for row in rows] for i, name in enumerate(header)}
    buf = io.BytesIO()
    pq.write_table(pa.table(columns), buf)
    atomic_write_bytes(path, buf.getvalue())
