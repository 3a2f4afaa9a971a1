"""The rule that picks theta_alpha from a sweep (the paper's Fig 9 choice, made explicit).

The paper says both J_v (integration value of speed) and J_e (difference area) should be low and
that weight was put on J_v. Made explicit and configurable:

    score(theta_alpha) = (w_v J_v/J_v,0 + w_e J_e/J_e,0) / (w_v + w_e)

where J_v,0 and J_e,0 are the no-brake values (theta_alpha = 0), so the no-brake case scores 1 and
a score below 1 is better than no brake, as in the semi-active benchmarks that normalise every
metric by the uncontrolled case. The selected theta_alpha is the case with the lowest score among
the cases that ran to the end (status ok) with finite J_v and J_e; a tie (equal to 1e-12) goes to
the smaller theta_alpha. Default weights (0.75, 0.25) put weight on J_v as the paper did.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pamarm.params import PamarmError, ParameterError

DEFAULT_WEIGHTS = (0.75, 0.25)


class SelectionError(PamarmError, RuntimeError):
    """No theta_alpha can be selected (e.g. the no-brake case failed, so nothing can be normalised)."""


@dataclass(frozen=True)
class Weights:
    """Weights of J_v and J_e in the selection score (non-negative, not both zero)."""

    speed: float
    area: float

    def __post_init__(self):
        for name, v in (("W_V", self.speed), ("W_E", self.area)):
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"--weights: {name} = {v:g} must be a finite number >= 0")
        if self.speed + self.area <= 0:
            raise ParameterError("--weights 0,0: at least one of W_V, W_E must be > 0")

    def text(self) -> str:
        return f"{self.speed:g},{self.area:g}"


def parse_weights(text: str | None) -> Weights:
    """``"W_V,W_E"`` (e.g. ``"0.75,0.25"``) to :class:`Weights`; ``None`` gives the defaults."""
    if text is None:
        return Weights(*DEFAULT_WEIGHTS)
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2:
        raise ParameterError(f"--weights {text}: expected two numbers W_V,W_E, e.g. 0.75,0.25")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ParameterError(f"--weights {text}: expected two numbers W_V,W_E, e.g. 0.75,0.25") from None
    return Weights(*values)


@dataclass(frozen=True)
class Selection:
    """The outcome of the rule: the chosen theta_alpha, and per-case normalised metrics and scores."""

    theta_alpha_deg: float
    weights: Weights
    speed_ratio: np.ndarray
    area_ratio: np.ndarray
    score: np.ndarray
    eligible: np.ndarray
    index: int


def select(angles_deg, speed_integral, difference_area, weights: Weights, ok=None) -> Selection:
    """Apply the rule to a sweep given as arrays (theta_alpha [deg], J_v [rad], J_e [rad s]); the
    case at theta_alpha = 0 is the no-brake normaliser. ``ok``: which cases ran to the end."""
    a = np.asarray(angles_deg, dtype=float)
    jv = np.asarray(speed_integral, dtype=float)
    je = np.asarray(difference_area, dtype=float)
    ok = np.ones(a.shape, dtype=bool) if ok is None else np.asarray(ok, dtype=bool)
    base = np.flatnonzero(a == 0.0)
    if base.size == 0:
        raise SelectionError("the sweep has no theta_alpha = 0 (no-brake) case to normalise by")
    b = int(base[0])
    if not (ok[b] and np.isfinite(jv[b]) and np.isfinite(je[b]) and jv[b] > 0 and je[b] > 0):
        raise SelectionError("the no-brake case (theta_alpha = 0) failed or has zero J_v or J_e; "
                             "nothing can be normalised")
    speed_ratio = jv / jv[b]
    area_ratio = je / je[b]
    score = (weights.speed * speed_ratio + weights.area * area_ratio) / (weights.speed + weights.area)
    eligible = ok & np.isfinite(score)
    best = np.nanmin(np.where(eligible, score, np.nan))
    # ties (within 1e-12) go to the smaller theta_alpha
    candidates = np.flatnonzero(eligible & (score <= best + 1e-12))
    chosen = int(candidates[np.argmin(a[candidates])])
    return Selection(float(a[chosen]), weights, speed_ratio, area_ratio, score, eligible, chosen)


def select_from_sweep(sweep, weights: Weights) -> Selection:
    return select(sweep.angles_deg, sweep.metric("speed_integral_rad"), sweep.metric("difference_area_rad_s"),
                  weights, ok=[c.ok for c in sweep.cases])
