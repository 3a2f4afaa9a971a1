"""Tables of a brake-law comparison: the markdown summary and the rows of every run and aggregate
(CSV, Parquet)."""

from __future__ import annotations

import math

from pamarm.study.compare import NORMALISED_KEYS, RAW_KEYS, Comparison


TABLE_COLUMNS = (
    ("law", "law"), ("setting_label", "setting"), ("jv_ratio", "J_v / off"), ("je_ratio", "J_e / off"),
    ("settling_ratio", "t_s / off"), ("jv_ratio_worst", "worst J_v / off"), ("je_ratio_worst", "worst J_e / off"),
    ("unsettled", "unsettled"), ("peak_brake_torque_nm", "peak torque [N m]"), ("brake_energy_j", "brake energy [J]"),
    ("rms_brake_cmd_v", "RMS command [V]"), ("beats_paper_both", "beats paper on J_v and J_e"), ("pareto", "Pareto"),
)


def markdown_table(c: Comparison, rows: list[dict] | None = None) -> str:
    """The best setting of each law (plus the paper's reference setting), best score first."""
    if rows is None:
        rows = sorted(c.best.values(), key=lambda s: s["score"])
        if c.reference not in rows:
            rows.append(c.reference)
    head = "| " + " | ".join(h for _, h in TABLE_COLUMNS) + " |"
    sep = "|" + "|".join("---" for _ in TABLE_COLUMNS) + "|"
    lines = [head, sep]
    for s in rows:
        cells = []
        for k, _ in TABLE_COLUMNS:
            v = s[k]
            if k == "beats_paper_both":
                cells.append(f"{v}/{s['compared']}")
            elif k == "pareto":
                cells.append("yes" if v else "no")
            elif isinstance(v, float):
                cells.append(f"{v:.3f}" if math.isfinite(v) else "n/a")
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def runs_table(c: Comparison) -> tuple[list[str], list[list]]:
    """(header, rows) of every run, for CSV and Parquet."""
    header = ["scenario", "load_n", "target_deg", "stiffness_nm_per_deg", "law", "setting", "status", *RAW_KEYS,
              *NORMALISED_KEYS]
    rows = [[r["scenario"], r["load_n"], r["target_deg"], r["stiffness_nm_per_deg"], r["law"], r["setting_label"],
             r["status"], *[r[k] for k in RAW_KEYS], *[r[k] for k in NORMALISED_KEYS]] for r in c.runs]
    return header, rows


def summary_table(c: Comparison) -> tuple[list[str], list[list]]:
    keys = ["law", "setting_label", "scenarios", "failed", "unsettled", "jv_ratio", "je_ratio", "settling_ratio",
            "jv_ratio_worst", "je_ratio_worst", "peak_brake_torque_nm", "brake_energy_j", "rms_brake_cmd_v",
            "beats_paper_both", "compared", "beats_paper_means", "pareto"]
    return keys, [[s[k] for k in keys] for s in c.summary]


def csv_text(header: list[str], rows: list[list]) -> str:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow(["" if (isinstance(v, float) and not math.isfinite(v)) else (f"{v:.10g}" if isinstance(v, float) else v)
                    for v in row])
    return buf.getvalue()
