"""The paper's qualitative claims, each turned into numbers this model can be checked against."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pamarm.metrics import step_metrics
from pamarm.units import RAD_PER_DEG

#: W_k + W_e counts as dissipated once it stays below this fraction of its peak.
ENERGY_FRACTION = 0.02
#: A J_v spread over theta_alpha = 10-40 deg below this fraction of the no-brake J_v counts as flat.
FLAT_SPREAD = 0.05
#: Top of the energy axis of the paper's Fig 11 [J].
PAPER_FIG11_TOP_J = 1.6


@dataclass(frozen=True)
class Claim:
    """One claim of the paper: what it says, where, the verdict for this model and the evidence."""

    figure: str
    statement: str
    verdict: str  # "reproduced", "partly reproduced", "not reproduced", "not checked"
    evidence: str


def oscillation_extrema(time, theta, target, band) -> int:
    """Local extrema of the angle lying outside the band around the target (half-cycles of ringing)."""
    theta = np.asarray(theta)
    d = np.diff(theta)
    nz = np.flatnonzero(d != 0)
    if nz.size < 2:
        return 0
    s = np.sign(d[nz])
    turns = nz[1:][s[1:] != s[:-1]]  # index of the sample at a turning point
    return int(np.count_nonzero(np.abs(theta[turns] - target) > band))


def energy_settle_time(time, energy, fraction=ENERGY_FRACTION) -> float:
    """Earliest time after which W_k + W_e stays below ``fraction`` of its peak; NaN if never."""
    energy = np.asarray(energy)
    above = np.flatnonzero(energy > fraction * np.max(energy))
    if above.size == 0:
        return float(time[0])
    if above[-1] + 1 >= len(time):
        return math.nan
    return float(time[above[-1] + 1])


def value_at(time, values, t) -> float:
    return float(np.interp(t, time, values))


def _pct(new, old) -> str:
    return f"{100.0 * (new - old) / old:+.0f} %"


def _f(v, fmt=".2f", none="never"):
    return none if v is None or not math.isfinite(v) else format(v, fmt)


def claim_suppression(none_m, brake_m, none_run, brake_run, rig, choice_deg) -> Claim:
    band = rig.sim.settle_band
    target = rig.task.target
    n0 = oscillation_extrema(none_run.time, none_run["theta"], target, band)
    n1 = oscillation_extrema(brake_run.time, brake_run["theta"], target, band)
    s0, s1 = none_m["settling_time_s"], brake_m["settling_time_s"]
    ok = (brake_m["overshoot_deg"] < band / RAD_PER_DEG and n1 < n0 and math.isfinite(s1)
          and (not math.isfinite(s0) or s1 < 0.5 * s0))
    evidence = (f"overshoot {none_m['overshoot_deg']:.2f} -> {brake_m['overshoot_deg']:.2f} deg; turning points "
                f"outside +-{band / RAD_PER_DEG:g} deg: {n0} -> {n1}; settling into +-{band / RAD_PER_DEG:g} deg "
                f"{_f(s0)} -> {_f(s1)} s; J_v {none_m['speed_integral_rad']:.3f} -> "
                f"{brake_m['speed_integral_rad']:.3f} rad ({_pct(brake_m['speed_integral_rad'], none_m['speed_integral_rad'])})")
    return Claim("Figs 8, 10", f"The energy law with theta_alpha = {choice_deg:g} deg suppresses the vibration "
                 "that the arm shows without brake control.", "reproduced" if ok else "not reproduced", evidence)


def claim_metrics_trend(sweep, selection, choice_deg) -> list[Claim]:
    a = sweep.angles_deg
    jv = sweep.metric("speed_integral_rad")
    je = sweep.metric("difference_area_rad_s")
    ok = np.array([c.ok for c in sweep.cases])
    braked = (a > 0) & ok & np.isfinite(jv) & np.isfinite(je)
    jv0, je0 = jv[a == 0][0], je[a == 0][0]
    out = []
    if not braked.any():
        return [Claim("Fig 9", "J_v and J_e against theta_alpha", "not checked", "no braked case ran to the end")]
    i_v = np.flatnonzero(braked)[np.argmin(jv[braked])]
    i_e = np.flatnonzero(braked)[np.argmin(je[braked])]
    mid = braked & (a >= 10) & (a <= 40)
    spread_v = (np.max(jv[mid]) - np.min(jv[mid])) / jv0 if mid.any() else math.nan
    spread_e = (np.max(je[mid]) - np.min(je[mid])) / je0 if mid.any() else math.nan
    lower_v = np.all(jv[braked] < jv0)
    lower_mid = mid.any() and np.all(jv[mid] < jv0) and np.all(je[mid] < je0)
    if not lower_mid:
        verdict = "not reproduced"
    elif spread_v < FLAT_SPREAD:
        verdict = "partly reproduced"
    else:
        verdict = "reproduced"
    out.append(Claim(
        "Fig 9", "J_v (integration value of speed) and J_e (difference area) are both lower with the brake than "
        "without, and they change with theta_alpha enough to make it a design choice.", verdict,
        f"no brake: J_v = {jv0:.3f} rad, J_e = {je0:.3f} rad s. Over theta_alpha = 1-{a.max():g} deg J_v lies in "
        f"{np.min(jv[braked]):.3f}-{np.max(jv[braked]):.3f} rad (every case below no brake: {'yes' if lower_v else 'no'}) "
        f"and J_e in {np.min(je[braked]):.3f}-{np.max(je[braked]):.3f} rad s. Over the paper's range 10-40 deg the spread "
        f"is {100 * spread_v:.1f} % of the no-brake J_v and {100 * spread_e:.1f} % of the no-brake J_e"
        + (f" (below {100 * FLAT_SPREAD:g} % for J_v: the model's curves are much flatter there than the paper's Fig 9 "
           f"suggests, whose axes span 1.2-4.8 and 0.4-1.6)." if spread_v < FLAT_SPREAD else ".")))
    sel = selection.theta_alpha_deg
    if choice_deg not in a:
        out.append(Claim("Fig 9", f"With the weight on J_v, theta_alpha = {choice_deg:g} deg is the best compromise.",
                         "not checked", f"theta_alpha = {choice_deg:g} deg is outside this task's range "
                         f"(at most {a.max():g} deg); the rule selects {sel:g} deg"))
        return out
    near = abs(sel - choice_deg) <= 5
    band = sweep.rig.sim.settle_band
    final_err = np.abs(sweep.metric("final_error_deg"))
    stuck = braked & (final_err > band / RAD_PER_DEG)
    flat = _band_text(a[braked][jv[braked] <= 1.01 * jv[i_v]])
    out.append(Claim(
        "Fig 9", f"With the weight on J_v, theta_alpha = {choice_deg:g} deg is the best compromise.",
        "reproduced" if abs(sel - choice_deg) <= 2 else ("partly reproduced" if near else "not reproduced"),
        f"J_v alone is lowest at {a[i_v]:g} deg ({jv[i_v]:.4f} rad; at {choice_deg:g} deg "
        f"{sweep.case(choice_deg).metrics['speed_integral_rad']:.4f} rad); J_e alone is lowest at {a[i_e]:g} deg "
        f"({je[i_e]:.4f} rad s); J_v stays within 1 % of its minimum for theta_alpha in {flat}, so where exactly the "
        f"minimum lies is not robust; the rule with weights {selection.weights.text()} selects {sel:g} deg "
        f"(score {selection.score[selection.index]:.4f} against {selection.score[list(a).index(choice_deg)]:.4f} at "
        f"{choice_deg:g} deg). "
        + (f"With theta_alpha in {_band_text(a[stuck])} the brake stops the arm outside the +-{band / RAD_PER_DEG:g} deg band "
           f"and holds it there (J_e up to {np.max(je[stuck]):.2f} rad s)." if stuck.any() else
           f"No braked case ends outside the +-{band / RAD_PER_DEG:g} deg band.")))
    return out


def _band_text(angles) -> str:
    """Angles [deg] as contiguous ranges: "12-35 deg" or "12-20, 25-35 deg"."""
    angles = sorted(float(a) for a in angles)
    if not angles:
        return "none"
    runs, start, prev = [], angles[0], angles[0]
    for a in angles[1:]:
        if a - prev > 1.0 + 1e-9:
            runs.append((start, prev))
            start = a
        prev = a
    runs.append((start, prev))
    return ", ".join(f"{lo:g}" if lo == hi else f"{lo:g}-{hi:g}" for lo, hi in runs) + " deg"


def claim_energy(none_run, brake_run, choice_deg) -> Claim:
    t0 = energy_settle_time(none_run.time, none_run["vibration_energy"])
    t1 = energy_settle_time(brake_run.time, brake_run["vibration_energy"])
    e0 = value_at(none_run.time, none_run["vibration_energy"], 1.0)
    e1 = value_at(brake_run.time, brake_run["vibration_energy"], 1.0)
    w0 = -none_run["work_brake"][-1]
    w1 = -brake_run["work_brake"][-1]
    peak = float(np.max(brake_run["vibration_energy"]))
    ok = math.isfinite(t1) and (not math.isfinite(t0) or t1 < t0)
    return Claim(
        "Fig 11", "With the brake, the mechanical energy that drives the vibration is dissipated faster.",
        "reproduced" if ok else "not reproduced",
        f"W_k + W_e stays below {100 * ENERGY_FRACTION:g} % of its peak from {_f(t0, '.3f')} s (no brake) and "
        f"{_f(t1, '.3f')} s (theta_alpha = {choice_deg:g} deg); at t = 1 s it is {e0:.3f} J against {e1:.4f} J; the "
        f"brake dissipates {w1:.3f} J in total against {w0:.3f} J for the brake left off. The peak of W_k + W_e is "
        f"{peak:.2f} J, " + ("above the 1.6 J end of the paper's Fig 11 axis (the elastic term is largest just after the "
                             "step)." if peak > PAPER_FIG11_TOP_J else "within the paper's Fig 11 axis (0-1.6 J).")
    )


#: Fraction of the horizon a measured run must cover before it can confirm Fig 10.
MIN_MEASURED_COVERAGE = 0.5


def measured_window(measured, run) -> float:
    """End of the time both a measured run (after its step) and a simulated one cover [s]."""
    return min(float(measured.after_step().time[-1]), float(run.time[-1]))


def model_metrics_over(run, rig, t_end: float) -> dict[str, float]:
    """Step metrics of a simulated run over [0, t_end], to compare with a measured run that long."""
    keep = run.time <= t_end + 1e-12
    return step_metrics(run.time[keep], run["theta"][keep], rig.task.target, rig.task.initial_angle,
                        rig.sim.settle_band)


def claim_model_vs_measured(measured, brake_run, rig, choice_deg) -> Claim:
    statement = ("The model reproduces the manipulator's measured response (dead time, rise time and motion) "
                 f"with theta_alpha = {choice_deg:g} deg.")
    if measured is None:
        return Claim("Fig 10", statement, "not checked",
                     "no measured run was given (pamarm reproduce --experiment CSV); pamarm ships no experimental data")
    m = measured.after_step()
    t_end = measured_window(measured, brake_run)
    keep = m.time <= t_end
    sim_theta = np.interp(m.time[keep], brake_run.time, brake_run["theta"])
    rms = float(np.sqrt(np.mean((m["theta"][keep] - sim_theta) ** 2))) / RAD_PER_DEG
    mm = measured_metrics(measured, rig)
    sm = model_metrics_over(brake_run, rig, t_end)  # the same window as the measured run
    ev = (f"over 0-{t_end:.2f} s the RMS angle difference is {rms:.2f} deg; overshoot {mm['overshoot_deg']:.2f} "
          f"(measured) against {sm['overshoot_deg']:.2f} deg (model); t90 {_f(mm['t90_s'], '.3f')} against "
          f"{_f(sm['t90_s'], '.3f')} s; J_v {mm['speed_integral_rad']:.3f} against {sm['speed_integral_rad']:.3f} rad")
    verdict = "reproduced" if rms <= 2.0 else ("partly reproduced" if rms <= 5.0 else "not reproduced")
    horizon = float(brake_run.time[-1])
    if t_end < MIN_MEASURED_COVERAGE * horizon:
        # a short (e.g. aborted) run says nothing about the vibration: it cannot reproduce the figure
        verdict = "not checked" if rms <= 2.0 else "not reproduced"
        ev += (f"; the measured run covers only {t_end:.2f} s of the {horizon:g} s horizon (at least "
               f"{100 * MIN_MEASURED_COVERAGE:g} % is needed to judge the response)")
    return Claim("Fig 10", statement, verdict, ev + " (agreement: RMS <= 2 deg reproduced, <= 5 deg partly).")


def measured_metrics(measured, rig) -> dict[str, float]:
    """The step metrics of a measured run over [0, sim.duration] (the same code as a simulation)."""
    m = measured.after_step()
    keep = m.time <= rig.sim.duration + 1e-9
    return step_metrics(m.time[keep], m["theta"][keep], rig.task.target, rig.task.initial_angle, rig.sim.settle_band)
