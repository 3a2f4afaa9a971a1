"""The reproduction report: conditions, metrics per case, the selection, the paper's claims with
verdicts, the sensitivity to calibrated parameters, assumptions and provenance."""

from __future__ import annotations

import dataclasses
import math
import platform
from dataclasses import dataclass

from pamarm.sim.signals import SIGNALS
from pamarm.study.document import Document, Literal
from pamarm.study.sensitivity import QUANTITIES, SELECTIONS, elasticity, quantity_label
from pamarm.study.section import PAPER_CASES_DEG
from pamarm.units import RAD_PER_DEG


#: Columns of the per-case tables: (header, metric key or special, format). The same cells are in
#: ``sweep.csv`` at full precision.
CASE_COLUMNS = (
    ("theta_alpha [deg]", "theta_alpha_deg", "g"),
    ("case", "case", ""),
    ("status", "status", ""),
    ("J_v [rad]", "speed_integral_rad", ".4f"),
    ("J_e [rad s]", "difference_area_rad_s", ".4f"),
    ("overshoot [deg]", "overshoot_deg", ".2f"),
    ("settling ±2° [s]", "settling_time_s", ".3f"),
    ("t90 [s]", "t90_s", ".3f"),
    ("final [deg]", "final_angle_deg", ".2f"),
    ("peak brake torque [N m]", "peak_brake_torque_nm", ".2f"),
    ("brake energy [J]", "brake_energy_j", ".3f"),
    ("score", "score", ".4f"),
)

#: Rig keys whose values nobody measured (they are listed with their values in the report).
ASSUMED_KEYS = (
    ("pneumatics.sonic_conductance", "calibrated: no-brake overshoot about 10 deg (Fig 8 axis ends at 70 deg)"),
    ("pneumatics.valve_time_constant", "calibrated assumption"),
    ("pneumatics.valve_dead_time", "calibrated assumption"),
    ("brake.coil_time_constant", "calibrated assumption (the paper reports a coil lag)"),
    ("arm.joint_damping", "calibrated assumption"),
    ("arm.pulley_radius", "assumption (not given; feasible pressures)"),
    ("arm.neutral_contraction", "assumption (not given)"),
    ("arm.neutral_angle", "assumption (not given)"),
    ("pneumatics.dead_volume", "assumption"),
    ("pneumatics.polytropic_index", "assumption (typical)"),
    ("brake.max_torque", "datasheet, unverified"),
    ("brake.off_torque", "assumption"),
    ("controller.sample_period", "assumption"),
)


@dataclass
class ReportInputs:
    """Everything the report is built from (filled in by :func:`pamarm.study.reproduce.reproduce`)."""

    rig: object
    rig_source: str
    rig_sha256: str
    sweep: object
    selection: object
    claims: list
    variants: list
    figures: dict  # file name -> (png bytes, caption)
    measured: object | None
    measured_metrics: dict | None
    command: list[str]
    version: str
    generated_utc: str
    seconds: float
    choice_deg: float
    baseline_quantities: dict
    sensitivity_summary: str
    #: the model's metrics over the measured run's window, and that window's end [s]
    model_window_metrics: dict | None = None
    window_end_s: float | None = None


def _fmt(v, fmt):
    if v is None:
        return "–"
    if isinstance(v, str):
        return v
    if isinstance(v, float) and not math.isfinite(v):
        return "–"
    return format(v, fmt) if fmt else str(v)


def case_row(sweep, selection, i: int) -> list[str]:
    c = sweep.cases[i]
    values = {"theta_alpha_deg": c.theta_alpha_deg, "case": "no brake" if c.theta_alpha_deg == 0 else "energy law",
              "status": c.status, "score": float(selection.score[i]), **c.metrics}
    return [_fmt(values[key], fmt) for _, key, fmt in CASE_COLUMNS]


def _muscle_assumption(rig) -> str:
    """The report's line on the muscle model (docs/muscles.md)."""
    m = rig.muscle
    if m.model == "mckibben":
        return (f"The muscles are braided McKibben muscles, not the paper's straight-fibre ones: Chou–Hannaford's force "
                f"with the Tondu–Lopez factor k = {m.end_factor:g} and a bladder term, the chamber volume from virtual "
                f"work (docs/muscles.md).")
    if m.model == "table":
        return (f"The muscles are given by a measured force map ({len(m.map_force)} points), not the paper's "
                f"straight-fibre model: fitted per contraction as F = a(eps) P - b(eps), the chamber volume from "
                f"virtual work (docs/muscles.md).")
    return ("The paper's static muscle model (mechanical equilibrium model) is not public: it is reconstructed "
            "(arc-shaped bulges, hoop-only rubber strain, virtual work), see the model specification.")


def _param_value(rig, key):
    section, name = key.split(".", 1)
    obj = getattr(rig, section)
    meta = {f.name: f.metadata for f in dataclasses.fields(obj)}[name]
    return getattr(obj, name), meta["unit"], meta["doc"]


def build_report(inp: ReportInputs) -> Document:
    rig, sweep, sel = inp.rig, inp.sweep, inp.selection
    t = rig.task
    doc = Document("Reproducing Tomori, Midorikawa & Nakamura (2013) with pamarm")
    paper = (abs(t.target / RAD_PER_DEG - 60) < 1e-9 and abs(t.stiffness * RAD_PER_DEG - 0.1) < 1e-9 and abs(t.load - 9.6) < 1e-9)
    verdicts = {c.verdict for c in inp.claims}
    doc.para(
        "H. Tomori, Y. Midorikawa, T. Nakamura, \"Vibration control of an artificial muscle manipulator with a "
        "magnetorheological fluid brake\", J. Phys.: Conf. Ser. 412 (2013) 012053. This report regenerates the "
        "paper's Figures 8–11 with pamarm's model of the rig and sets the numbers beside the paper's claims. "
        f"The rule selects **theta_alpha = {sel.theta_alpha_deg:g} deg** (the paper chose {inp.choice_deg:g} deg). "
        f"Claims: {sum(c.verdict == 'reproduced' for c in inp.claims)} reproduced, "
        f"{sum(c.verdict == 'partly reproduced' for c in inp.claims)} partly, "
        f"{sum(c.verdict == 'not reproduced' for c in inp.claims)} not reproduced, "
        f"{sum(c.verdict == 'not checked' for c in inp.claims)} not checked."
        if verdicts else "")

    doc.heading("Conditions")
    doc.table(["quantity", "value", "paper"], [
        ["desired angle theta_d", f"{t.target / RAD_PER_DEG:g} deg", "60 deg"],
        ["joint stiffness", f"{t.stiffness * RAD_PER_DEG:g} N m/deg", "0.1 N m/deg"],
        ["load at the link tip", f"{t.load:g} N", "9.6 N"],
        ["initial angle (at rest, hanging = 0)", f"{t.initial_angle / RAD_PER_DEG:g} deg", "0 deg"],
        ["horizon after the step command", f"{rig.sim.duration:g} s", "6 s (Figs 8, 10)"],
        ["theta_alpha sweep", f"{sweep.angles_deg.min():g}–{sweep.angles_deg.max():g} deg, "
                              f"{len(sweep.cases)} cases", "0–50 deg (Fig 9)"],
        ["no brake (theta_alpha = 0)", f"brake fitted and off: off-state torque {rig.brake.off_torque:g} N m",
         "\"Non_MR brake\""],
        ["brake law", f"energy law eq (13), denominator `{rig.controller.denominator}`, spring "
                      f"`{rig.controller.spring}`, load model `{rig.controller.load_model}`", "eqs 1–13"],
        ["integration step, control period", f"{rig.sim.dt:g} s, {rig.controller.sample_period:g} s", "not given"],
    ])
    if not paper:
        doc.para("**These conditions differ from the paper's** (60 deg, 0.1 N m/deg, 9.6 N); the paper's numbers "
                 "and claims are then only a loose reference.")

    doc.heading("Metrics per case")
    doc.para("J_v = ∫|dθ/dt| dt is the paper's integration value of speed and J_e = ∫|θd − θ| dt its difference "
             "area, over the whole horizon; the score is the selection rule's (1 = no brake, lower is better). "
             "Every value is in `sweep.csv`, at full precision, with every metric of `pamarm simulate --json`.")
    idx = [i for i, c in enumerate(sweep.cases) if c.theta_alpha_deg in (0, *PAPER_CASES_DEG)
           or c.theta_alpha_deg == sel.theta_alpha_deg]
    doc.table([h for h, _, _ in CASE_COLUMNS], [case_row(sweep, sel, i) for i in idx],
              caption="The paper's cases and the selected one.")
    for name in ("fig8.png", "fig9.png"):
        if name in inp.figures:
            png, caption = inp.figures[name]
            doc.figure(name, png, caption)

    doc.heading("Selected theta_alpha")
    w = sel.weights
    doc.para(f"Rule: score = (w_v·J_v/J_v,0 + w_e·J_e/J_e,0)/(w_v + w_e), with J_v,0 and J_e,0 the no-brake values; "
             f"the lowest score among the cases that ran to the end wins, a tie goes to the smaller theta_alpha. "
             f"Weights w_v = {w.speed:g}, w_e = {w.area:g} (`--weights {w.text()}`). "
             f"Selected: **{sel.theta_alpha_deg:g} deg**, score {sel.score[sel.index]:.4f} "
             f"(J_v {sel.speed_ratio[sel.index]:.3f} and J_e {sel.area_ratio[sel.index]:.3f} of no brake).")

    doc.heading("The paper's claims")
    doc.table(["figure", "claim", "this model"], [[c.figure, c.statement, f"**{c.verdict}**"] for c in inp.claims])
    doc.bullets([f"**{c.figure}, {c.verdict}.** {c.evidence}" for c in inp.claims])
    for name in ("fig10.png", "fig11.png"):
        if name in inp.figures:
            png, caption = inp.figures[name]
            doc.figure(name, png, caption)

    if inp.measured is not None:
        doc.heading("Measured run")
        m = inp.measured
        meta = "; ".join(f"{k}: {v}" for k, v in m.metadata.items()) or "none"
        csv_names = {s[0]: s[2] for s in SIGNALS}
        # the path and the metadata are the user's text: never markup (a <script> stays text)
        doc.para(["Source ", Literal(m.source), f": {len(m)} samples from {m.time[0]:g} to {m.time[-1]:g} s, columns "
                  f"{', '.join('`' + csv_names[k] + '`' for k in m.columns)}. Metadata: ", Literal(meta), "."])
        mm = inp.measured_metrics
        sim = inp.model_window_metrics or {}
        window = f", over 0-{inp.window_end_s:.2f} s" if inp.window_end_s is not None else ""
        doc.table(["metric", f"measured{window}", f"model, theta_alpha = {inp.choice_deg:g} deg{window}"], [
            [k, _fmt(mm.get(k), ".4f"), _fmt(sim.get(k), ".4f")] for k in
            ("speed_integral_rad", "difference_area_rad_s", "overshoot_deg", "settling_time_s", "t90_s",
             "final_angle_deg")])

    doc.heading("Sensitivity to the calibrated parameters")
    if inp.variants:
        doc.para("The whole sweep rerun with one parameter scaled, all else fixed. The elasticity "
                 "ln(q_high/q_low)/ln(p_high/p_low) ranks how strongly each parameter moves each quantity "
                 "(1: in proportion).")
        header = (["parameter", "value"] + [quantity_label(label, inp.choice_deg) + (f" [{unit}]" if unit else "")
                                            for _, label, unit, _ in QUANTITIES]
                  + [f"{label} [deg]" for _, label in SELECTIONS])
        base = inp.baseline_quantities
        rows = [["(baseline)", "rig"] + [_fmt(base[k], f) for k, _, _, f in QUANTITIES]
                + [_fmt(base[k], "g") for k, _ in SELECTIONS]]
        for v in inp.variants:
            rows.append([f"`{v.key}` × {v.factor:g}", f"{v.value:.4g}"]
                        + [_fmt(v.quantities[k], f) for k, _, _, f in QUANTITIES]
                        + [_fmt(v.quantities[k], "g") for k, _ in SELECTIONS])
        doc.table(header, rows)
        erows = []
        by_key: dict[str, list] = {}
        for v in inp.variants:
            by_key.setdefault(v.key, []).append(v)
        for key, vs in by_key.items():
            if len(vs) >= 2:
                lo, hi = min(vs, key=lambda v: v.value), max(vs, key=lambda v: v.value)
                erows.append([f"`{key}`"] + [_fmt(elasticity(lo, hi, k), "+.2f") for k, _, _, _ in QUANTITIES]
                             + [f"{_fmt(lo.quantities[k], 'g')} → {_fmt(hi.quantities[k], 'g')}" for k, _ in SELECTIONS])
        doc.table(["parameter"] + [quantity_label(label, inp.choice_deg) for _, label, _, _ in QUANTITIES]
                  + [f"{label}, low → high" for _, label in SELECTIONS],
                  erows, caption="Elasticities (from the low to the high value) and the shift of the selections.")
        doc.para(inp.sensitivity_summary)
    else:
        doc.para("Not run (`--no-sensitivity`).")

    doc.heading("Assumptions the result depends on")
    doc.bullets([
        _muscle_assumption(rig),
        "The pneumatic, damping and brake-lag constants are not in the paper: they are assumed, and the sonic "
        "conductance is calibrated so that the no-brake overshoot is about 10 deg. Fig 8 therefore matches the "
        "paper's no-brake ceiling by construction, not as independent evidence.",
        "The paper's link inertia (4.8e-6 kg m²) is implausible; the plant and W_k use "
        f"I = I_G + M2 l'G² + m_L l² = {rig.inertia:.4f} kg m².",
        "Eq (13)'s denominator is read as theta_alpha (constant) and W_e uses the loaded muscle's "
        + ("K_i = Ka_i P_i with Ka_i" if rig.muscle.model == "straight_fibre" else
           "own stiffness K_i = Ka_i P_i - kb_i with Ka_i and kb_i")
        + " at the target contraction; F_L is the full gravity torque over r.",
        "The brake map is linear from 0–5 V to T_off … T_max; coil lag is first order; torque is speed-independent.",
    ])
    rows = []
    for key, source in ASSUMED_KEYS:
        value, unit, doc_ = _param_value(rig, key)
        rows.append([f"`{key}`", f"{value:g}", unit, source, doc_])
    doc.table(["key", "value", "unit", "source", "meaning"], rows)

    doc.heading("Provenance")
    doc.table(["item", "value"], [
        ["package", f"pamarm {inp.version}"],
        ["rig file", Literal(inp.rig_source)],
        ["rig SHA-256 (canonical TOML, `config.toml` here)", f"`{inp.rig_sha256}`"],
        ["command line", Literal(" ".join(inp.command))],
        ["generated (UTC)", inp.generated_utc],
        ["Python, platform", f"{platform.python_version()}, {platform.system()} {platform.machine()}"],
        ["run time", f"{inp.seconds:.1f} s"],
    ])

    doc.heading("Appendix: the whole sweep")
    doc.table([h for h, _, _ in CASE_COLUMNS], [case_row(sweep, sel, i) for i in range(len(sweep.cases))],
              caption="One row per theta_alpha, as in `sweep.csv`.")
    return doc
