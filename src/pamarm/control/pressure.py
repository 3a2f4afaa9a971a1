"""Pressure controller from the static muscle model (model_spec §4).

For a target angle θd and joint stiffness S_d, solve at the contractions ε_i(θd):

    r n_p (a1 P1 − b1 − a2 P2 + b2)       = τ_L(θd)     (static torque balance)
    r² n_p (Ka1 P1 − kb1 + Ka2 P2 − kb2)  = S_d         (joint stiffness)

with τ_L(θ) = (M2 g l'G + m_L g l) sinθ. It is feed-forward: the paper's part 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pamarm.models.arm import contractions
from pamarm.models.muscle import STRAIGHT_FIBRE_RANGE, MuscleTable
from pamarm.errors import PamarmError
from pamarm.units import RAD_PER_DEG

if TYPE_CHECKING:  # the rig is read by attribute: control sits below the parameter sets
    from pamarm.params import Rig


class InfeasibleError(PamarmError, ValueError):
    """The requested angle and stiffness cannot be held within the muscles' limits."""


#: Operating range of the contraction ratio in which the straight-fibre model is trusted (model_spec
#: §4); every muscle table carries its own model's range (``MuscleTable.operating_range``).
CONTRACTION_RANGE = STRAIGHT_FIBRE_RANGE


@dataclass(frozen=True)
class PressureSet:
    """Gauge pressures [Pa] for one pose, with the contractions and spring slopes used."""

    flexor: float
    extensor: float
    eps_flexor: float
    eps_extensor: float
    area_slope_flexor: float  # Ka1 [m]
    area_slope_extensor: float  # Ka2 [m]
    resistance_slope_flexor: float = 0.0  # kb1 [N/m]: the stiffness is Ka P − kb
    resistance_slope_extensor: float = 0.0  # kb2 [N/m]


def table_values(table: MuscleTable, eps: float) -> tuple[float, float, float, float]:
    """(a, b, Ka, kb) of ``table`` at contraction ``eps``: linear interpolation on its uniform grid,
    ε clamped to it (as :meth:`MuscleTable.interpolate`, for one point without NumPy's overhead)."""
    n = table.n
    e = min(max(float(eps), table.eps_min), table.eps_max)
    s = (e - table.eps_min) * ((n - 1) / (table.eps_max - table.eps_min))
    i = min(int(s), n - 2)
    w = s - i
    values = []
    for col in (table.area, table.resistance, table.area_slope, table.resistance_slope):
        lo = col.item(i)  # a Python float: NumPy's scalars make this four times slower
        values.append(lo + w * (col.item(i + 1) - lo))
    return tuple(values)


def _solve2(a11: float, a12: float, a21: float, a22: float, b1: float, b2: float) -> tuple[float, float]:
    """The solution of the 2x2 system [[a11, a12], [a21, a22]] x = (b1, b2), by Cramer's rule."""
    det = a11 * a22 - a12 * a21
    return (b1 * a22 - a12 * b2) / det, (a11 * b2 - a21 * b1) / det


def solve_pressures(rig: Rig, table: MuscleTable, angle: float, stiffness: float) -> PressureSet:
    """The two gauge pressures that hold ``angle`` [rad] with joint stiffness ``stiffness`` [N m/rad]."""
    a_, m = rig.arm, rig.muscle
    r, n_p = a_.pulley_radius, m.muscles_per_side
    e1, e2 = contractions(angle, a_.neutral_contraction, r, a_.neutral_angle, m.total_length)
    for side, e in (("flexor", e1), ("extensor", e2)):
        lo, hi = table.operating_range
        if not lo < e < hi:
            raise InfeasibleError(
                f"angle {angle / RAD_PER_DEG:.4g} deg puts the {side} muscle at contraction {e:.4f}, "
                f"outside the model's range ({lo}, {hi}); change task.target or arm geometry"
            )
    a1, b1, ka1, kb1 = table_values(table, e1)
    a2, b2, ka2, kb2 = table_values(table, e2)
    torque = rig.gravity_moment * math.sin(angle)
    p1, p2 = _solve2(r * n_p * a1, -r * n_p * a2, r * r * n_p * ka1, r * r * n_p * ka2,
                     torque + r * n_p * (b1 - b2), stiffness + r * r * n_p * (kb1 + kb2))
    pmax = rig.pneumatics.max_pressure
    for side, p in (("flexor", p1), ("extensor", p2)):
        if p < 0.0:
            raise InfeasibleError(
                f"holding {angle / RAD_PER_DEG:.4g} deg with stiffness {stiffness * RAD_PER_DEG:.4g} N m/deg needs "
                f"{p / 1e3:.1f} kPa in the {side} muscle, below 0 kPa; raise task.stiffness"
            )
        if p > pmax:
            raise InfeasibleError(
                f"holding {angle / RAD_PER_DEG:.4g} deg with stiffness {stiffness * RAD_PER_DEG:.4g} N m/deg needs "
                f"{p / 1e3:.1f} kPa in the {side} muscle, above pneumatics.max_pressure = {pmax / 1e3:.0f} kPa"
            )
    # the static model must actually pull (a P > b) on both sides for the linear solve to hold
    for side, a, b, p in (("flexor", a1, b1, p1), ("extensor", a2, b2, p2)):
        if a * p - b <= 0.0:
            raise InfeasibleError(
                f"at {angle / RAD_PER_DEG:.4g} deg the {side} muscle would be slack ({p / 1e3:.1f} kPa does not "
                f"overcome its rubber resistance {b:.1f} N); raise task.stiffness"
            )
    return PressureSet(p1, p2, float(e1), float(e2), ka1, ka2, kb1, kb2)


def feasible_stiffness(rig: Rig, table: MuscleTable, angle: float) -> tuple[float, float] | None:
    """The joint stiffnesses [N m/rad] for which :func:`solve_pressures` succeeds at ``angle``, as a
    closed interval (lo, hi), or ``None`` when none does (or the angle is outside the model's range).

    The pressures are affine in the stiffness, so every limit (0 <= P <= P_max, a P > b) bounds it
    from one side.
    """
    a_, m = rig.arm, rig.muscle
    r, n_p = a_.pulley_radius, m.muscles_per_side
    e1, e2 = contractions(angle, a_.neutral_contraction, r, a_.neutral_angle, m.total_length)
    lo_eps, hi_eps = table.operating_range
    if not (lo_eps < e1 < hi_eps and lo_eps < e2 < hi_eps):
        return None
    a1, b1, ka1, kb1 = table_values(table, e1)
    a2, b2, ka2, kb2 = table_values(table, e2)
    lhs = (r * n_p * a1, -r * n_p * a2, r * r * n_p * ka1, r * r * n_p * ka2)
    base = _solve2(*lhs, rig.gravity_moment * math.sin(angle) + r * n_p * (b1 - b2), r * r * n_p * (kb1 + kb2))
    slope = _solve2(*lhs, 0.0, 1.0)
    lo, hi = 1e-3, 1e3  # the bounds of task.stiffness
    pmax = rig.pneumatics.max_pressure
    # each constraint c + d S >= 0
    constraints = [(base[0], slope[0]), (base[1], slope[1]), (pmax - base[0], -slope[0]), (pmax - base[1], -slope[1]),
                   (a1 * base[0] - b1, a1 * slope[0]), (a2 * base[1] - b2, a2 * slope[1])]
    for c, d in constraints:
        if d > 0.0:
            lo = max(lo, -c / d)
        elif d < 0.0:
            hi = min(hi, -c / d)
        elif c < 0.0:
            return None
    return (lo, hi) if lo <= hi else None


def _infeasible_task(rig: Rig, table: MuscleTable, name: str, angle: float, exc: InfeasibleError) -> InfeasibleError:
    stiffness = rig.task.stiffness
    span = feasible_stiffness(rig, table, angle)
    if span is None:
        allowed = f"no task.stiffness is feasible at {angle / RAD_PER_DEG:.4g} deg"
    else:
        allowed = f"feasible task.stiffness at {angle / RAD_PER_DEG:.4g} deg: {span[0] * RAD_PER_DEG:.4g} to {span[1] * RAD_PER_DEG:.4g} N m/deg"
    return InfeasibleError(f"task.{name} = {angle / RAD_PER_DEG:.4g} deg with task.stiffness = {stiffness * RAD_PER_DEG:.4g} N m/deg "
                           f"is infeasible: {exc}; {allowed}")


class PressureController:
    """Discrete-time feed-forward pressure controller: a step from the initial pose's pressures to
    the target's at t = 0, held between samples (model_spec §4)."""

    def __init__(self, rig: Rig, table: MuscleTable):
        t = rig.task
        self.sample_period = rig.controller.sample_period
        try:
            self.target = solve_pressures(rig, table, t.target, t.stiffness)
        except InfeasibleError as exc:
            raise _infeasible_task(rig, table, "target", t.target, exc) from None
        if t.initial_pressure == "hold":
            try:
                self.initial = solve_pressures(rig, table, t.initial_angle, t.stiffness)
            except InfeasibleError as exc:
                raise _infeasible_task(rig, table, "initial_angle", t.initial_angle, exc) from None
        else:
            self.initial = PressureSet(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def command(self, time: float) -> tuple[float, float]:
        """Gauge pressure commands [Pa] held over the sample starting at ``time`` [s]."""
        s = self.target if time >= 0.0 else self.initial
        return s.flexor, s.extensor
