"""What a run will cost, computed from its rig before it starts, and the limits a command holds it to.

Every value of a rig can be within its range and the combination still be absurd: ``sim.dt =
1e-12`` is a valid step, but 6 s of it is 6e12 steps (a day and a half); an hour at a 20 µs control
period records 1.8e8 samples (40 GiB). A command computes the cost first and refuses a run above
a limit in one line, unless ``--allow-large`` confirms it (and even then not one that cannot fit in
the machine's memory).

* **Work**: integration steps, ``round(duration / sample_period) * round(sample_period / dt)``.
  A control sample of the reference solver counts as :data:`REFERENCE_STEPS_PER_SAMPLE` steps
  (its measured cost: about 2 ms a sample at rtol 1e-8 against 71 ns a step of the kernel).
  Limit :data:`MAX_STEPS` a run: about 70 s of one core at the kernel's speed.
* **Memory**: the recorded signals (one row per control sample, every signal, 8 bytes each, plus
  the noise table when there is noise), times :data:`WORKING_FACTOR` for the metrics' and the
  figure's temporaries, times the runs a command holds at once (the workers of a sweep). Limit:
  :data:`MAX_MEMORY_BYTES` or half the machine's memory, whichever is less.
* **Disk** (``simulate --out``): the CSV, at most :data:`CSV_BYTES_PER_VALUE` bytes a value; the
  output folder's free space is checked before the run.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from pamarm._text import size_text
from pamarm.params import ParameterError, Rig

MAX_STEPS = 1_000_000_000
REFERENCE_STEPS_PER_SAMPLE = 30_000
MAX_MEMORY_BYTES = 4 * 2**30
#: the peak memory of a run over its recorded signals (metrics' temporaries, the figure's paths)
WORKING_FACTOR = 2
#: ``%.12g`` and a comma: at most 20 characters a value (``-1.23456789012e-100,``)
CSV_BYTES_PER_VALUE = 20
ALLOW_FLAG = "--allow-large"


class CostError(ParameterError):
    """A run (or a study) would cost more than its limit."""


@dataclass(frozen=True)
class RunCost:
    """The cost of one run of a rig."""

    steps: int  # integration steps (or the reference solver's equivalent)
    samples: int  # recorded rows
    memory_bytes: int  # peak, estimated
    csv_bytes: int  # timeseries.csv, at most


def _counts():
    """Signals recorded a row and columns of the noise table (imported here: this module stays light)."""
    from pamarm.models.sensors import NOISE_COLUMNS
    from pamarm.sim.signals import N_SIGNALS

    return N_SIGNALS, NOISE_COLUMNS


def run_cost(rig: Rig) -> RunCost:
    """Steps, samples, memory and CSV size of one run of ``rig`` (exact counts, estimated bytes)."""
    return cost_of(rig.sim.dt, rig.controller.sample_period, rig.sim.duration, rig.sim.integrator,
                   noisy=bool(rig.sensors.angle_noise or rig.sensors.force_noise or rig.sensors.pressure_noise))


def cost_of(dt: float, sample_period: float, duration: float, integrator: str = "fixed", noisy: bool = False) -> RunCost:
    n_signals, n_noise = _counts()
    periods = int(round(duration / sample_period))
    per_sample = int(round(sample_period / dt))
    steps = periods * (REFERENCE_STEPS_PER_SAMPLE if integrator == "reference" else per_sample)
    rows = periods + 1
    columns = n_signals + (n_noise if noisy else 0)
    return RunCost(steps=steps, samples=rows, memory_bytes=rows * columns * 8 * WORKING_FACTOR,
                   csv_bytes=rows * n_signals * CSV_BYTES_PER_VALUE)


def physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def memory_limit() -> int:
    phys = physical_memory()
    return min(MAX_MEMORY_BYTES, phys // 2) if phys else MAX_MEMORY_BYTES


def check_cost(cost: RunCost, *, allow_large: bool = False, at_once: int = 1, what: str = "the run",
               detail: str = "") -> RunCost:
    """Refuse ``cost`` (:class:`CostError`, one line) above the limits unless ``allow_large``;
    ``at_once`` runs held in memory together (a sweep's workers). ``detail`` names the values
    that set the cost (e.g. ``sim.dt = 1e-12 s``)."""
    hint = f"; pass {ALLOW_FLAG} to run it anyway"
    who = f"{what} ({detail})" if detail else what
    if cost.steps > MAX_STEPS and not allow_large:
        raise CostError(f"{who} would take {cost.steps:.3g} integration steps, more than the limit of "
                        f"{MAX_STEPS:.0e} a run (one to a few minutes of one core); check sim.dt, sim.duration and "
                        f"controller.sample_period{hint}")
    memory = cost.memory_bytes * max(1, at_once)
    need = (f"{who} would need about {size_text(memory)} of memory for {cost.samples:,} recorded samples"
            + (f" a run, {at_once} runs at once" if at_once > 1 else ""))
    phys = physical_memory()
    if phys and memory > phys:
        raise CostError(f"{need}, more than this machine's {size_text(phys)}; shorten sim.duration or lengthen "
                        f"controller.sample_period")
    if memory > memory_limit() and not allow_large:
        raise CostError(f"{need}, more than the limit of {size_text(memory_limit())}; shorten sim.duration or "
                        f"lengthen controller.sample_period{hint}")
    return cost


def describe(rig: Rig) -> str:
    """The values that set a run's cost, for a message."""
    s = rig.sim
    text = f"sim.duration = {s.duration:g} s, controller.sample_period = {rig.controller.sample_period:g} s"
    return text + (", sim.integrator = reference" if s.integrator == "reference" else f", sim.dt = {s.dt:g} s")


def check_rig(rig: Rig, *, allow_large: bool = False, at_once: int = 1, what: str = "the run") -> RunCost:
    """:func:`check_cost` of one run of ``rig``."""
    return check_cost(run_cost(rig), allow_large=allow_large, at_once=at_once, what=what, detail=describe(rig))
