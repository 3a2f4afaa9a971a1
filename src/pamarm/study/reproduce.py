"""``pamarm reproduce``: the paper's whole study in one call, written into one folder.

Everything is computed first and written last, into a staging folder that replaces the output
folder's files as a whole (:class:`pamarm._files.OutputFolder`): a failure, a kill or a full disk
part-way leaves the previous set of files, never a mix of old and new figures from different runs.
"""

from __future__ import annotations

import datetime as _dt
import math
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from pamarm._version import __version__
from pamarm.figures import fig8_angle_cases, fig9_sweep, fig10_comparison, fig11_energy, figure_png
from pamarm.io.config import rig_hash, rig_to_toml
from pamarm._files import OutputFolder
from pamarm.params import Rig
from pamarm.sim.engine import simulate
from pamarm.study import claims as C
from pamarm.study.report import ReportInputs, build_report
from pamarm.study.selection import Weights, select_from_sweep
from pamarm.study.sensitivity import (DEFAULT_VARIANTS, QUANTITIES, SELECTIONS, elasticity, quantity_label,
                                     run_sensitivity, study_quantities)
from pamarm.study.section import PAPER_CASES_DEG, PAPER_CHOICE_DEG, PAPER_SWEEP_DEG, case_rig, run_sweep, sweep_csv
from pamarm.units import RAD_PER_DEG

FILES = ("fig8.png", "fig9.png", "fig10.png", "fig11.png", "sweep.csv", "sensitivity.csv", "report.md",
         "report.html", "config.toml")

@dataclass
class Reproduction:
    """What :func:`reproduce` computed and wrote."""

    out_dir: Path
    files: list[Path]
    sweep: object
    selection: object
    claims: list
    variants: list
    seconds: float

def _sensitivity_csv(baseline: dict, variants) -> str:
    keys = [q[0] for q in QUANTITIES] + [q[0] for q in SELECTIONS]
    lines = [",".join(["parameter", "factor", "value", *keys])]
    lines.append(",".join(["baseline", "1", "", *(_c(baseline[k]) for k in keys)]))
    for v in variants:
        lines.append(",".join([v.key, f"{v.factor:g}", f"{v.value:.10g}", *(_c(v.quantities[k]) for k in keys)]))
    return "\n".join(lines) + "\n"

def _c(v) -> str:
    return "" if v is None or not math.isfinite(v) else f"{v:.10g}"

def sensitivity_summary(variants, choice_deg: float = PAPER_CHOICE_DEG) -> str:
    """One paragraph: which parameter moves each quantity most."""
    by_key: dict[str, list] = {}
    for v in variants:
        by_key.setdefault(v.key, []).append(v)
    pairs = {k: (min(vs, key=lambda v: v.value), max(vs, key=lambda v: v.value)) for k, vs in by_key.items()
             if len(vs) >= 2}
    if not pairs:
        return ""
    parts = []
    for q, label, _, _ in QUANTITIES:
        el = {k: elasticity(lo, hi, q) for k, (lo, hi) in pairs.items()}
        el = {k: e for k, e in el.items() if math.isfinite(e)}
        if el:
            k = max(el, key=lambda k: abs(el[k]))
            parts.append(f"{quantity_label(label, choice_deg)}: `{k}` (elasticity {el[k]:+.2f})")
    shift = {k: abs(hi.quantities["selected_deg"] - lo.quantities["selected_deg"]) for k, (lo, hi) in pairs.items()}
    shift = {k: s for k, s in shift.items() if math.isfinite(s)}
    text = "Largest effect on " + "; ".join(parts) + "."
    if shift:
        k = max(shift, key=shift.get)
        text += f" The selected theta_alpha moves most with `{k}` ({shift[k]:g} deg between its low and high value)."
    return text

def reproduce(rig: Rig, out_dir: str | Path, *, weights: Weights, measured=None, sensitivity: bool = True,
              variants=DEFAULT_VARIANTS, rig_source: str = "built-in rig tomori2013", command: list[str] | None = None,
              progress: Callable[[str], None] | None = None, angles_deg=PAPER_SWEEP_DEG, overwrite: bool = False,
              label: str | None = None, overwrite_label: str = "--overwrite",
              before: Callable[[], None] | None = None) -> Reproduction:
    """Run the study on ``rig`` and write :data:`FILES` into ``out_dir`` (as a whole; the folder is
    locked and checked before the study starts; an earlier output there is replaced only with
    ``overwrite``). ``before`` is called once the folder is open, before the study (the command
    line loads or compiles the kernel there, after a bad ``--out`` has been refused)."""
    start = _time.perf_counter()
    with OutputFolder(out_dir, FILES, command=command, overwrite=overwrite, label=label,
                      overwrite_label=overwrite_label) as folder:
        if before is not None:
            before()
        rep = _reproduce(rig, folder, weights=weights, measured=measured, sensitivity=sensitivity, variants=variants,
                         rig_source=rig_source, command=command, progress=progress, angles_deg=angles_deg)
    rep.seconds = _time.perf_counter() - start
    if progress:
        progress(f"done in {rep.seconds:.1f} s: {len(rep.files)} files in {rep.out_dir}")
    return rep


def _reproduce(rig: Rig, folder: OutputFolder, *, weights, measured, sensitivity, variants, rig_source, command,
               progress, angles_deg) -> Reproduction:
    start = _time.perf_counter()
    say = progress or (lambda _msg: None)
    out = folder.path
    choice = float(PAPER_CHOICE_DEG)
    keep = (0.0, *map(float, PAPER_CASES_DEG))
    say(f"sweep: theta_alpha 0-{max(angles_deg)} deg (the first run compiles or loads the kernel)")
    sweep = run_sweep(rig, angles_deg, keep=keep, progress=say)
    selection = select_from_sweep(sweep, weights)
    say(f"selection: theta_alpha = {selection.theta_alpha_deg:g} deg (weights {weights.text()})")
    runs = {a: r for a, r in sweep.results.items()}
    if choice not in runs:  # a rig whose task does not allow 30 deg: use the selected case instead
        choice = selection.theta_alpha_deg
        r_rig, law = case_rig(rig, choice)
        runs[choice] = simulate(r_rig, law=law, throw=False)
    none_run, brake_run = runs[0.0], runs[choice]
    none_m, brake_m = sweep.baseline.metrics, sweep.case(choice).metrics

    baseline_q = study_quantities(sweep, weights, choice)
    found = []
    if sensitivity:
        found = run_sensitivity(rig, weights, variants, angles_deg, progress=say, choice_deg=choice)

    claims = [C.claim_suppression(none_m, brake_m, none_run, brake_run, rig, choice),
              *C.claim_metrics_trend(sweep, selection, float(PAPER_CHOICE_DEG)),
              C.claim_energy(none_run, brake_run, choice),
              C.claim_model_vs_measured(measured, brake_run, rig, choice)]
    mm = C.measured_metrics(measured, rig) if measured is not None else None

    say("figures: fig8-fig11")
    t = rig.task
    conditions = (f"theta_d = {t.target / RAD_PER_DEG:g} deg, stiffness {t.stiffness * RAD_PER_DEG:g} N m/deg, "
                  f"load {t.load:g} N")
    fig8_runs = {a: runs[a] for a in sorted(runs) if a in keep}
    figures = {
        "fig8.png": (figure_png(fig8_angle_cases(fig8_runs, t.target, rig.sim.duration, conditions)),
                     "Fig 8: joint angle against time for no brake and theta_alpha = 10, 20, 30, 40 deg; the inset "
                     "enlarges the first second around the target."),
        "fig9.png": (figure_png(fig9_sweep(sweep.angles_deg, sweep.metric("speed_integral_rad"),
                                           sweep.metric("difference_area_rad_s"), paper_cases_deg=PAPER_CASES_DEG,
                                           selected_deg=selection.theta_alpha_deg, weights_text=weights.text(),
                                           paper_choice_deg=PAPER_CHOICE_DEG)),
                     "Fig 9: J_v (left axis) and J_e (right axis) against theta_alpha, 1 deg steps; circles mark the "
                     "paper's four cases, the green line the selected theta_alpha."),
        "fig10.png": (figure_png(fig10_comparison(none_run, brake_run, target_rad=t.target, theta_alpha_deg=choice,
                                                  duration=rig.sim.duration, measured=measured,
                                                  measured_label=f"measured: {Path(measured.source).name}"
                                                  if measured is not None else "")),
                      f"Fig 10: no brake against theta_alpha = {choice:g} deg (simulation)"
                      + (", with the measured run." if measured is not None else "; no measured run was given.")),
        "fig11.png": (figure_png(fig11_energy(none_run, brake_run, theta_alpha_deg=choice, duration=rig.sim.duration)),
                      f"Fig 11: W_k + W_e (eqs 1–10, from the sensors) and the energy the brake has dissipated, no "
                      f"brake against theta_alpha = {choice:g} deg; the inset shows W_k + W_e on a log scale."),
    }
    extra = {"speed_integral_ratio": selection.speed_ratio, "difference_area_ratio": selection.area_ratio,
             "score": selection.score}
    sweep_text = sweep_csv(sweep, extra)
    sens_text = _sensitivity_csv(baseline_q, found)

    say("report: report.md, report.html")
    inputs = ReportInputs(
        rig=rig, rig_source=rig_source, rig_sha256=rig_hash(rig), sweep=sweep, selection=selection, claims=claims,
        variants=found, figures=figures, measured=measured, measured_metrics=mm,
        command=command or ["pamarm", "reproduce"], version=__version__,
        generated_utc=_dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S"),
        seconds=_time.perf_counter() - start, choice_deg=choice, baseline_quantities=baseline_q,
        sensitivity_summary=sensitivity_summary(found, choice),
        model_window_metrics=None if measured is None else C.model_metrics_over(
            brake_run, rig, C.measured_window(measured, brake_run)),
        window_end_s=None if measured is None else C.measured_window(measured, brake_run))
    doc = build_report(inputs)

    written = []
    for name, (png, _) in figures.items():
        folder.file(name).write_bytes(png)
        written.append(out / name)
    for name, text in (("sweep.csv", sweep_text), ("sensitivity.csv", sens_text), ("report.md", doc.markdown()),
                       ("report.html", doc.html()), ("config.toml", rig_to_toml(rig))):
        folder.file(name).write_text(text, encoding="utf-8")
        written.append(out / name)
    seconds = _time.perf_counter() - start
    return Reproduction(out, written, sweep, selection, claims, found, seconds)

#: the verdicts of the paper's claims, in the order the summary line gives them
VERDICT_ORDER = ("reproduced", "partly reproduced", "not reproduced", "not checked")


def claims_summary(claims) -> str:
    """The claims' verdicts counted, each with the figures it covers (a figure once, "; " between
    figures as the report names them): "2 reproduced (Figs 8, 10; Fig 11), 1 not checked (Fig 10)"."""
    groups: dict[str, list[str]] = {}
    for c in claims:
        groups.setdefault(c.verdict, []).append(c.figure)
    order = [v for v in VERDICT_ORDER if v in groups] + [v for v in groups if v not in VERDICT_ORDER]
    return ", ".join(f"{len(groups[v])} {v} ({'; '.join(dict.fromkeys(groups[v]))})" for v in order)


def selected_summary(rep: Reproduction) -> str:
    """One line for stdout."""
    s = rep.selection
    return (f"selected theta_alpha = {s.theta_alpha_deg:g} deg (score {s.score[s.index]:.4f}, weights "
            f"{s.weights.text()}); claims: {claims_summary(rep.claims) or 'none'} (report.md has each); "
            f"files in {rep.out_dir}")

__all__ = ["FILES", "Reproduction", "claims_summary", "reproduce", "selected_summary"]
