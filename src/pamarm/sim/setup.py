"""Everything a run needs, computed once from a rig: tables, controllers and the packed records.

What depends only on a part of the rig is cached on that part (the muscle table and its packed
form on the muscle section, the drive map on the brake section, a law's compiled function on the
law), so that the cases of a sweep, which change a few keys each, pay only for what they change.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import os
from pathlib import Path
from typing import Callable

import numpy as np

from pamarm._files import atomic_output
from pamarm._jit import call, is_cached
from pamarm.control.laws import law_function, law_parameters, yield_map_arrays
from pamarm.control.pressure import PressureController
from pamarm.control.registry import get_law
from pamarm.models.driver import driver_record
from pamarm.models.muscle import MuscleTable
from pamarm.models.muscles import build_table
from pamarm.models.sensors import NOISE_COLUMNS
from pamarm.params import MuscleParams, Rig
from pamarm.sim import signals as S
from pamarm.sim.kernel import simulate_kernel
from pamarm.sim.model import plant_record
from pamarm.sim.schemes import MIDPOINT, SCHEME_IDS
from pamarm.sim.tick import command_ring

#: Called once a process, before the kernel is first compiled when the disk cache does not hold it
#: (the command line sets it to print a notice; a library user may set it too).
compile_notice: Callable[[], None] | None = None
_cache_checked = False
_noticed = False


def _check_cache() -> None:
    global _cache_checked, _noticed
    _cache_checked = True
    if compile_notice is not None and not is_cached(simulate_kernel):
        _noticed = True
        compile_notice()


#: The current driver's PI loop is stepped at no more than this under the midpoint scheme [s]
#: (it models a fast analog loop; the first-order scheme steps it at sim.dt, as it always did).
CURRENT_DRIVER_MAX_STEP = 1e-4


def _table_arrays(table: MuscleTable) -> dict[str, np.ndarray]:
    """The table as plain arrays for the disk cache (no pickles: ``fit_residual`` None is NaN)."""
    out = {f.name: np.asarray(getattr(table, f.name), dtype=float) for f in dataclasses.fields(table)
           if f.name != "fit_residual"}
    out["fit_residual"] = np.asarray(math.nan if table.fit_residual is None else table.fit_residual)
    return out


def _table_from_arrays(stored) -> MuscleTable:
    values = {k: (v.item() if v.ndim == 0 else v) for k, v in stored.items()}
    values["operating_range"] = tuple(float(v) for v in values["operating_range"])
    if math.isnan(values["fit_residual"]):
        values["fit_residual"] = None
    return MuscleTable(**values)


def cache_dir() -> Path:
    """Where pamarm keeps what it computes once per machine: ``$PAMARM_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/pamarm`` (``~/.cache/pamarm``)."""
    root = os.environ.get("PAMARM_CACHE_DIR")
    if root:
        return Path(root)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "pamarm"


@functools.lru_cache(maxsize=1)
def _models_fingerprint() -> str:
    root = Path(__file__).resolve().parent.parent / "models"
    h = hashlib.sha256()
    for path in sorted(root.glob("*.py")):
        h.update(path.name.encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=32)
def muscle_table(params: MuscleParams) -> MuscleTable:
    """The static muscle table for a muscle parameter set. It depends on nothing else, so it is
    cached in the process and on disk (:func:`cache_dir`, keyed on the parameters and the source of
    the models): building it takes a third of a second, about as much as the rest of a process's
    start. A cache that cannot be read or written is passed over."""
    key = hashlib.sha256(repr(dataclasses.astuple(params)).encode() + _models_fingerprint().encode()).hexdigest()
    path = cache_dir() / "muscle-tables" / f"{key[:32]}.npz"
    try:
        with np.load(path, allow_pickle=False) as stored:
            return _table_from_arrays(stored)
    except (OSError, ValueError, TypeError, KeyError):
        pass
    table = build_table(params)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_output(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **_table_arrays(table))
    except OSError:  # a read-only home: build it in every process
        pass
    return table


@functools.lru_cache(maxsize=32)
def packed_table(params: MuscleParams) -> np.ndarray:
    """The muscle table of ``params`` packed for the compiled code (read-only, shared)."""
    packed = muscle_table(params).packed()
    packed.setflags(write=False)
    return packed


@functools.lru_cache(maxsize=64)
def drive_map(brake) -> tuple[np.ndarray, np.ndarray]:
    """The drive map arrays of a brake section (read-only, shared)."""
    mv, my = yield_map_arrays(brake)
    mv.setflags(write=False)
    my.setflags(write=False)
    return mv, my


def drive_steps(rig: Rig) -> tuple[int, float]:
    """(driver steps per integration stage, driver step [s]) for the rig's scheme: the euler scheme
    steps the drive once per step; the midpoint scheme twice (to the half step and on), the
    current driver in sub-steps of at most :data:`CURRENT_DRIVER_MAX_STEP`."""
    dt = rig.sim.dt
    if SCHEME_IDS[rig.sim.scheme] != MIDPOINT:
        return 1, dt
    half = 0.5 * dt
    n = 1 if rig.brake.driver == "voltage" else max(1, math.ceil(half / CURRENT_DRIVER_MAX_STEP * (1 - 1e-12)))
    return n, half / n


class Setup:
    """Everything a run needs, computed once from a rig: tables, controller, packed records."""

    def __init__(self, rig: Rig, law: str | None = None):
        self.rig = rig
        self.law = law or rig.controller.law
        self.law_id = get_law(self.law).law_id
        self.table = muscle_table(rig.muscle)
        self.packed_table = packed_table(rig.muscle)
        self.pressure = PressureController(rig, self.table)
        tgt = self.pressure.target
        self.law_params = law_parameters(rig, tgt.area_slope_flexor, tgt.area_slope_extensor, self.law,
                                         tgt.resistance_slope_flexor, tgt.resistance_slope_extensor)
        self.law_fn = law_function(self.law)
        self.map_voltage, self.map_yield = drive_map(rig.brake)
        self.plant = plant_record(rig, self.table)
        self.scheme = SCHEME_IDS[rig.sim.scheme]
        self.drive_substeps, driver_dt = drive_steps(rig)
        self.driver = driver_record(rig.brake, driver_dt)
        period = rig.controller.sample_period
        self.steps_per_period = int(round(period / rig.sim.dt))
        self.n_periods = int(round(rig.sim.duration / period))
        self.delay_periods = int(round(rig.pneumatics.valve_dead_time / period))
        self.p_initial = (float(self.pressure.initial.flexor), float(self.pressure.initial.extensor))
        self.p_target = (float(self.pressure.target.flexor), float(self.pressure.target.extensor))
        self.task = (rig.task.target, rig.task.initial_angle, rig.sim.settle_band)

    def noise(self, rows: int | None = None) -> np.ndarray:
        """The pre-drawn sensor noise, one row per control sample (``rows``, default the run's);
        empty when the sensors are noise-free."""
        s = self.rig.sensors
        if s.angle_noise == 0.0 and s.force_noise == 0.0 and s.pressure_noise == 0.0:
            return np.zeros((0, NOISE_COLUMNS))
        rng = np.random.default_rng(s.seed)
        return rng.standard_normal((self.n_periods + 1 if rows is None else rows, NOISE_COLUMNS))

    def ring(self) -> np.ndarray:
        """A fresh dead-time ring at the initial commands."""
        return command_ring(self.delay_periods, *self.p_initial)

    def output(self, record: bool = True) -> np.ndarray:
        """A buffer for the run's rows (with ``record=False``: none, the kernel keeps only the metrics)."""
        return np.empty((self.n_periods + 1 if record else 0, S.N_SIGNALS))

    def run_kernel(self, out: np.ndarray | None = None):
        """Run the compiled kernel into ``out`` (default: a new buffer of every row; a buffer of no
        rows records nothing); returns (status, rows, steps, out, metrics)."""
        if out is None:
            out = self.output()
        if not _cache_checked:
            _check_cache()
        status, rows, steps, metrics = call(simulate_kernel, 
            self.plant, self.driver, self.drive_substeps, self.packed_table, self.map_voltage, self.map_yield,
            self.law_id, self.law_fn, self.law_params, self.noise(), self.n_periods, self.steps_per_period,
            self.delay_periods, self.p_initial, self.p_target, self.scheme, self.ring(), out, self.task,
        )
        return int(status), int(rows), int(steps), out, metrics
