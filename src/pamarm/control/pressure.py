"""Pressure controller from the static muscle model (model_spec §4).

For a target angle θd and joint stiffness S_d, solve at the contractions ε_i(θd):

    r n_p (a1 P1 − b1 − a2 P2 + b2)       = τ_L(θd)     (static torque balance)
    r² n_p (Ka1 P1 − kb1 + Ka2 P2 − kb2)  = S_d         (joint stiffness)

with τ_L(θ) = (M2 g l'G + m_L g l) sinθ. It is feed-forward: the paper's part 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pamarm.models.arm import contractions
from pamarm.models.muscle import MuscleTable
from pamarm.params import DEG, PamarmError, Rig


class InfeasibleError(PamarmError, ValueError):
    """The requested angle and stiffness cannot be held within the muscles' limits."""


#: Operating range of the contraction ratio in which the static model is trusted (model_spec §4).
CONTRACTION_RANGE = (0.01, 0.32)


@dataclass(frozen=True)
class PressureSet:
    """Gauge pressures [Pa] for one pose, with the contractions and spring slopes used."""

    flexor: float
    extensor: float
    eps_flexor: float
    eps_extensor: float
    area_slope_flexor: float  # Ka1 [m]
    area_slope_extensor: float  # Ka2 [m]


def solve_pressures(rig: Rig, table: MuscleTable, angle: float, stiffness: float) -> PressureSet:
    """The two gauge pressures that hold ``angle`` [rad] with joint stiffness ``stiffness`` [N m/rad]."""
    a_, m = rig.arm, rig.muscle
    r, n_p = a_.pulley_radius, m.muscles_per_side
    e1, e2 = contractions(angle, a_.neutral_contraction, r, a_.neutral_angle, m.total_length)
    for side, e in (("flexor", e1), ("extensor", e2)):
        lo, hi = CONTRACTION_RANGE
        if not lo < e < hi:
            raise InfeasibleError(
                f"angle {angle / DEG:.4g} deg puts the {side} muscle at contraction {e:.4f}, "
                f"outside the model's range ({lo}, {hi}); change task.target or arm geometry"
            )
    a1, b1, ka1, kb1, _ = (float(v) for v in table.interpolate(e1))
    a2, b2, ka2, kb2, _ = (float(v) for v in table.interpolate(e2))
    torque = rig.gravity_moment * math.sin(angle)
    lhs = np.array([[r * n_p * a1, -r * n_p * a2], [r * r * n_p * ka1, r * r * n_p * ka2]])
    rhs = np.array([torque + r * n_p * (b1 - b2), stiffness + r * r * n_p * (kb1 + kb2)])
    p1, p2 = np.linalg.solve(lhs, rhs)
    pmax = rig.pneumatics.max_pressure
    for side, p in (("flexor", p1), ("extensor", p2)):
        if p < 0.0:
            raise InfeasibleError(
                f"holding {angle / DEG:.4g} deg with stiffness {stiffness * DEG:.4g} N m/deg needs "
                f"{p / 1e3:.1f} kPa in the {side} muscle, below 0 kPa; raise task.stiffness"
            )
        if p > pmax:
            raise InfeasibleError(
                f"holding {angle / DEG:.4g} deg with stiffness {stiffness * DEG:.4g} N m/deg needs "
                f"{p / 1e3:.1f} kPa in the {side} muscle, above pneumatics.max_pressure = {pmax / 1e3:.0f} kPa"
            )
    # the static model must actually pull (a P > b) on both sides for the linear solve to hold
    for side, a, b, p in (("flexor", a1, b1, p1), ("extensor", a2, b2, p2)):
        if a * p - b <= 0.0:
            raise InfeasibleError(
                f"at {angle / DEG:.4g} deg the {side} muscle would be slack ({p / 1e3:.1f} kPa does not "
                f"overcome its rubber resistance {b:.1f} N); raise task.stiffness"
            )
    return PressureSet(float(p1), float(p2), float(e1), float(e2), ka1, ka2)


class PressureController:
    """Discrete-time feed-forward pressure controller: a step from the initial pose's pressures to
    the target's at t = 0, held between samples (model_spec §4)."""

    def __init__(self, rig: Rig, table: MuscleTable):
        t = rig.task
        self.sample_period = rig.controller.sample_period
        self.target = solve_pressures(rig, table, t.target, t.stiffness)
        if t.initial_pressure == "hold":
            self.initial = solve_pressures(rig, table, t.initial_angle, t.stiffness)
        else:
            self.initial = PressureSet(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def command(self, time: float) -> tuple[float, float]:
        """Gauge pressure commands [Pa] held over the sample starting at ``time`` [s]."""
        s = self.target if time >= 0.0 else self.initial
        return s.flexor, s.extensor
