"""Set up and run a simulation of a rig; return one :class:`SimulationResult`."""

from __future__ import annotations

import time as _time
from typing import NamedTuple

import numpy as np

from pamarm.params import Rig
from pamarm.sim.result import SimulationError, SimulationResult, finish_run
from pamarm.sim.setup import Setup, muscle_table
from pamarm.sim.status import Status

__all__ = ["Setup", "SimulationError", "SimulationResult", "Status", "muscle_table", "run", "simulate"]


class Run(NamedTuple):
    """A run without a result object (for sweeps): status code, rows written, steps, the row
    buffer (its first ``rows`` rows are the run) and the metrics by key."""

    status: int
    rows: int
    steps: int
    data: np.ndarray
    metrics: dict


def run(rig: Rig, law: str | None = None, out: np.ndarray | None = None) -> Run:
    """A run by the rig's integrator, without building a result: the fixed-step kernel into
    ``out`` (reused by sweeps), or the reference solver."""
    if rig.sim.integrator == "reference":
        r = simulate(rig, law=law, throw=False)
        return Run(int(Status[r.status.upper()]), len(r), int(r.stats["steps"]), r.data, r.metrics)
    status, rows, steps, data, metrics = Setup(rig, law).run_kernel(out)
    return Run(status, rows, steps, data, metrics._asdict())


def simulate(rig: Rig, *, law: str | None = None, throw: bool = True) -> SimulationResult:
    """Simulate the step task of ``rig`` with brake law ``law`` (default: ``rig.controller.law``).

    Raises :class:`SimulationError` on a non-finite state or a violated bound unless
    ``throw=False``, in which case the result carries the status and the rows computed so far.
    With ``sim.integrator = "reference"`` the run goes through :func:`pamarm.sim.reference.simulate_reference`.
    """
    if rig.sim.integrator == "reference":
        from pamarm.sim.reference import simulate_reference

        return simulate_reference(rig, law=law, method=rig.sim.reference_method, rtol=rig.sim.reference_rtol,
                                  throw=throw)
    setup = Setup(rig, law)
    start = _time.perf_counter()
    status, rows, steps, data, metrics = setup.run_kernel()
    elapsed = _time.perf_counter() - start
    return finish_run(rig, setup, status, data[:rows], metrics,
                      stats={"steps": steps, "control_samples": rows, "kernel_seconds": elapsed}, throw=throw)
