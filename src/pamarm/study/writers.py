"""The files of ``compare`` and ``tune`` (the same from the command line and the Python API),
written into an open :class:`pamarm._files.OutputFolder` (they replace its files together)."""

from __future__ import annotations

import json

COMPARE_FILES = ("runs.csv", "summary.csv", "comparison.md", "comparison.json", "pareto.png", "responses.png",
                 "driver.png", "runs.parquet")
TUNE_FILES = ("tune.json", "landscape.csv", "landscape.png")


def comparison_document(rig, result, command: list[str] | None) -> dict:
    """The JSON summary of a comparison (``comparison.json``, ``pamarm compare --json``)."""
    from pamarm.io.output import json_safe
    from pamarm.study.driver import driver_summary
    from pamarm.study.findings import findings

    return json_safe({
        "command": command,
        "scenarios": [s.describe() for s in result.scenarios],
        "skipped": result.skipped,
        "reference": dict(result.reference),
        "best": dict(result.best),
        "summary": result.summary,
        "findings": findings(result),
        "driver": driver_summary(rig),
    })


def write_comparison(folder, rig, result, document: dict, *, plot: bool = True) -> None:
    from pamarm.study import tables as C

    h, rows = C.runs_table(result)
    folder.file("runs.csv").write_text(C.csv_text(h, rows), encoding="utf-8")
    _parquet(folder.file("runs.parquet"), h, rows)
    h, rows = C.summary_table(result)
    folder.file("summary.csv").write_text(C.csv_text(h, rows), encoding="utf-8")
    md = ["# Brake laws compared", "",
          f"{len(result.scenarios)} scenarios; every metric divided by the brake-off run of the same scenario; "
          "each law at the setting of its sweep with the lowest J_v/off + J_e/off (the paper's reference last).",
          "", C.markdown_table(result), *[f"- {n}" for n in document["findings"]], ""]
    folder.file("comparison.md").write_text("\n".join(md), encoding="utf-8")
    folder.file("comparison.json").write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    if plot:
        from pamarm.plotting import save_figure
        from pamarm.study.comparison_figures import pareto_figure, response_panels
        from pamarm.study.driver import driver_figure

        save_figure(pareto_figure(result), folder.file("pareto.png"))
        save_figure(response_panels(rig, result), folder.file("responses.png"))
        save_figure(driver_figure(rig), folder.file("driver.png"))


def _parquet(path, header, rows) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = {name: [row[i] for row in rows] for i, name in enumerate(header)}
    pq.write_table(pa.table(columns), path)


def landscape_table(result) -> tuple[list[str], list[list]]:
    """(header, rows) of a tuning's landscape: the value (named with its unit), the set objective,
    each scenario's objective."""
    from pamarm._keys import unit_suffix

    fp = result.parameter
    header = [f"{fp.key}_{unit_suffix(fp.unit)}" if fp.unit else fp.key, "set_objective",
              *[s.name for s in result.scenarios]]
    rows = [[fp.display(x), result.set_objective[i], *result.landscape[:, i]] for i, x in enumerate(result.grid)]
    return header, rows


def tune_document(result, command: list[str] | None) -> dict:
    from pamarm.io.output import json_safe

    return json_safe(dict(result.to_dict(), command=command))


def write_tuning(folder, result, document: dict, *, plot: bool = True) -> None:
    from pamarm.study import tables as C

    folder.file("tune.json").write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    header, rows = landscape_table(result)
    folder.file("landscape.csv").write_text(C.csv_text(header, rows), encoding="utf-8")
    if plot:
        from pamarm.plotting import save_figure
        from pamarm.study.tune import landscape_figure

        save_figure(landscape_figure(result), folder.file("landscape.png"))
