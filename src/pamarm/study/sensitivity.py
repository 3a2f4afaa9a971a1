"""Sensitivity of the study to the calibrated parameters nobody measured.

For each parameter the whole theta_alpha sweep is rerun with the parameter scaled down and up (all
else fixed), and the quantities the paper's claims rest on are compared: the no-brake overshoot,
J_v and J_e at the paper's theta_alpha = 30 deg relative to no brake, the settling time there, and
the theta_alpha the selection rule picks. The normalised sensitivity (elasticity) of a quantity q
to a parameter p is ln(q_high/q_low) / ln(p_high/p_low): 1 means q moves in proportion to p.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from pamarm.params import Rig
from pamarm.study.selection import SelectionError, Weights, select_from_sweep
from pamarm.study.section import PAPER_CHOICE_DEG, PAPER_SWEEP_DEG, run_sweep

#: (rig key, factors): the pneumatic conductance is the knob the no-brake overshoot was calibrated
#: with, so it gets a narrow range; the coil lag spans an ideal current driver (5 ms) to a slow
#: experiment-like coil (50 ms); the joint damping is halved and doubled.
DEFAULT_VARIANTS: tuple[tuple[str, tuple[float, ...]], ...] = (
    ("pneumatics.sonic_conductance", (0.75, 1.25)),
    ("brake.coil_time_constant", (0.25, 2.5)),
    ("arm.joint_damping", (0.5, 2.0)),
)

#: The continuous quantities reported for every variant (key, label, unit, format); their
#: elasticities are reported too.
QUANTITIES = (
    ("overshoot_none_deg", "no-brake overshoot", "deg", ".2f"),
    ("speed_ratio_choice", "J_v({choice} deg) / J_v(no brake)", "", ".3f"),
    ("area_ratio_choice", "J_e({choice} deg) / J_e(no brake)", "", ".3f"),
    ("overshoot_choice_deg", "overshoot at {choice} deg", "deg", ".2f"),
    ("settling_choice_s", "settling at {choice} deg", "s", ".3f"),
)


def quantity_label(label: str, choice_deg: float) -> str:
    """A label of :data:`QUANTITIES` for the theta_alpha the study is judged at (the paper's 30 deg,
    or the selected one when the task does not allow 30 deg)."""
    return label.format(choice=f"{choice_deg:g}")
#: The selections reported for every variant (key, label): with the given weights, and by J_v alone.
SELECTIONS = (
    ("selected_deg", "selected theta_alpha"),
    ("selected_speed_only_deg", "theta_alpha of lowest J_v"),
)


@dataclass(frozen=True)
class Variant:
    """One rerun of the sweep: which parameter, its factor and value, and the resulting quantities."""

    key: str
    factor: float
    value: float
    quantities: dict[str, float]


def _get(rig: Rig, key: str) -> float:
    section, name = key.split(".", 1)
    return float(getattr(getattr(rig, section), name))


def _with(rig: Rig, key: str, value: float) -> Rig:
    section, name = key.split(".", 1)
    return rig.replace(**{section: {name: value}})


def study_quantities(sweep, weights: Weights, choice_deg: float = PAPER_CHOICE_DEG) -> dict[str, float]:
    """The quantities of :data:`QUANTITIES` and :data:`SELECTIONS` from one sweep."""
    base = sweep.baseline
    try:
        choice = sweep.case(choice_deg)
    except KeyError:
        choice = None
    try:
        selected = select_from_sweep(sweep, weights).theta_alpha_deg
        speed_only = select_from_sweep(sweep, Weights(1.0, 0.0)).theta_alpha_deg
    except SelectionError:
        selected = speed_only = math.nan
    nan = math.nan

    def ratio(key):
        if choice is None or not choice.ok or not base.ok:
            return nan
        return choice.metrics[key] / base.metrics[key]

    return {
        "overshoot_none_deg": base.metrics["overshoot_deg"] if base.ok else nan,
        "speed_ratio_choice": ratio("speed_integral_rad"),
        "area_ratio_choice": ratio("difference_area_rad_s"),
        "overshoot_choice_deg": choice.metrics["overshoot_deg"] if choice is not None and choice.ok else nan,
        "settling_choice_s": choice.metrics["settling_time_s"] if choice is not None and choice.ok else nan,
        "selected_deg": selected,
        "selected_speed_only_deg": speed_only,
    }


def run_sensitivity(rig: Rig, weights: Weights, variants=DEFAULT_VARIANTS, angles_deg=PAPER_SWEEP_DEG,
                    progress: Callable[[str], None] | None = None,
                    choice_deg: float = PAPER_CHOICE_DEG) -> list[Variant]:
    """Rerun the sweep for every (key, factor) of ``variants``; parameters that are zero are skipped
    (a factor cannot move them)."""
    out = []
    todo = [(k, f) for k, fs in variants for f in fs]
    for i, (key, factor) in enumerate(todo):
        base_value = _get(rig, key)
        if base_value == 0.0:
            continue
        value = base_value * factor
        sweep = run_sweep(_with(rig, key, value), angles_deg)
        out.append(Variant(key, factor, value, study_quantities(sweep, weights, choice_deg)))
        if progress:
            progress(f"sensitivity: {i + 1}/{len(todo)} sweeps ({key} x {factor:g})")
    return out


def elasticity(low: Variant, high: Variant, quantity: str) -> float:
    """ln(q_high/q_low) / ln(p_high/p_low); NaN when q changes sign or is zero or undefined."""
    ql, qh = low.quantities[quantity], high.quantities[quantity]
    if not (math.isfinite(ql) and math.isfinite(qh)) or ql * qh <= 0:
        return math.nan
    return math.log(qh / ql) / math.log(high.value / low.value)
