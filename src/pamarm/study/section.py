"""The paper's study of the dissipation section (Figs 8, 9): one run per theta_alpha.

theta_alpha = 0 is the paper's "Non_MR brake" case: the energy law is off (law ``none``; the brake
is fitted and gives its off-state torque). Every other theta_alpha runs the energy law with that
dissipation section. A failed case records its status and NaN metrics instead of stopping the sweep.
"""

from __future__ import annotations

import io
import math
import time as _time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from pamarm.metrics import METRIC_KEYS
from pamarm.params import ParameterError, Rig
from pamarm.sim.engine import simulate
from pamarm.sim.result import SimulationResult
from pamarm.units import RAD_PER_DEG


#: The paper's sweep: theta_alpha from 0 to 50 deg in 1 deg steps (Fig 9's axis).
PAPER_SWEEP_DEG = tuple(range(0, 51))
#: The dissipation sections the paper simulated (Fig 8) and marked in Fig 9.
PAPER_CASES_DEG = (10, 20, 30, 40)
#: The paper's choice.
PAPER_CHOICE_DEG = 30

#: Columns of ``sweep.csv`` before the metrics.
LEAD_COLUMNS = ("theta_alpha_deg", "law", "status")


@dataclass(frozen=True)
class SweepCase:
    """One case of a sweep: its theta_alpha, law, status, message and metrics (NaN if undefined)."""

    theta_alpha_deg: float
    law: str
    status: str
    message: str
    metrics: dict[str, float]

    @property
    def ok(self) -> bool:
        return self.status == "ok"


@dataclass(frozen=True, eq=False)
class Sweep:
    """The cases of a theta_alpha sweep in order, the rig they share, and the full results kept."""

    rig: Rig
    cases: tuple[SweepCase, ...]
    results: dict[float, SimulationResult] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def angles_deg(self) -> np.ndarray:
        return np.array([c.theta_alpha_deg for c in self.cases])

    def metric(self, key: str) -> np.ndarray:
        return np.array([c.metrics.get(key, math.nan) for c in self.cases], dtype=float)

    def case(self, theta_alpha_deg: float) -> SweepCase:
        for c in self.cases:
            if abs(c.theta_alpha_deg - theta_alpha_deg) < 1e-9:
                return c
        raise KeyError(f"theta_alpha = {theta_alpha_deg:g} deg is not in the sweep")

    @property
    def baseline(self) -> SweepCase:
        """The no-brake case (theta_alpha = 0)."""
        return self.case(0.0)


def case_rig(rig: Rig, theta_alpha_deg: float) -> tuple[Rig, str]:
    """The rig and law of one sweep case (theta_alpha = 0: law none)."""
    if theta_alpha_deg == 0:
        return rig, "none"
    return rig.replace(controller={"dissipation_section": theta_alpha_deg * RAD_PER_DEG}), "energy"


def sweep_angles(rig: Rig, angles_deg=PAPER_SWEEP_DEG) -> tuple[float, ...]:
    """The requested angles that the rig's task allows: 0 < theta_alpha <= theta_d - theta_0."""
    span = (rig.task.target - rig.task.initial_angle) / RAD_PER_DEG
    if span <= 0:
        raise ParameterError(f"task.target = {rig.task.target / RAD_PER_DEG:g} deg: the theta_alpha sweep needs a rising "
                             f"step (target above task.initial_angle = {rig.task.initial_angle / RAD_PER_DEG:g} deg)")
    return tuple(float(a) for a in angles_deg if 0 <= a <= span + 1e-9)


def run_sweep(rig: Rig, angles_deg=PAPER_SWEEP_DEG, *, keep=(), progress: Callable[[str], None] | None = None) -> Sweep:
    """Run one case per theta_alpha [deg] (0 = no brake); keep the full results of ``keep`` angles."""
    angles = sweep_angles(rig, angles_deg)
    if 0.0 not in angles:
        angles = (0.0, *angles)
    cases, results = [], {}
    start = _time.perf_counter()
    report_every = max(1, len(angles) // 5)
    for i, a in enumerate(angles):
        r_rig, law = case_rig(rig, a)
        result = simulate(r_rig, law=law, throw=False)
        metrics = {k: float(result.metrics.get(k, math.nan)) for k in METRIC_KEYS}
        cases.append(SweepCase(a, law, result.status, result.message, metrics))
        if any(abs(a - k) < 1e-9 for k in keep):
            results[a] = result
        if progress and ((i + 1) % report_every == 0 or i + 1 == len(angles)):
            progress(f"sweep: {i + 1}/{len(angles)} cases (theta_alpha = {a:g} deg)")
    return Sweep(rig=rig, cases=tuple(cases), results=results, seconds=_time.perf_counter() - start)


def _cell(v) -> str:
    if isinstance(v, str):
        return v
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return f"{v:.10g}"


def sweep_csv(sweep: Sweep, extra: dict[str, np.ndarray] | None = None) -> str:
    """``sweep.csv``: one row per case: theta_alpha_deg, law, status, every metric of
    ``pamarm simulate --json``, then the ``extra`` columns (e.g. the selection scores).
    Undefined values (a run that never settles, a failed case) are empty cells."""
    extra = extra or {}
    header = [*LEAD_COLUMNS, *METRIC_KEYS, *extra]
    buf = io.StringIO()
    buf.write(",".join(header) + "\n")
    for i, c in enumerate(sweep.cases):
        cells = [_cell(c.theta_alpha_deg), c.law, c.status]
        cells += [_cell(c.metrics.get(k, math.nan)) for k in METRIC_KEYS]
        cells += [_cell(float(v[i])) for v in extra.values()]
        buf.write(",".join(cells) + "\n")
    return buf.getvalue()
