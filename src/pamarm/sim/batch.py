"""Many runs of the fixed-step kernel in one compiled call: the path of sweeps.

A sweep runs thousands of cases of the same rig with a few keys changed. Run one by one, each case
pays for a call from Python into the kernel: the named records (plant, drive, law) unboxed field by
field, the argument types looked up, a dead-time ring and a result built. :func:`run_setups` packs
the records of many cases (each from its own :class:`~pamarm.sim.setup.Setup`, so every case is
validated and set up exactly as :func:`pamarm.sim.engine.simulate` sets it up) into two arrays, one
row a case, and runs them all in :func:`batch_kernel`: a compiled loop that rebuilds each case's
records from its row and calls the very same :func:`~pamarm.sim.kernel.simulate_kernel` (inlined).
The metrics come back as one array, and the signals a sweep keeps (``series``), decimated, as another.

The results are those of ``simulate()`` case by case, bit for bit (``tests/test_batch.py``): the
same compiled step on the same values; only the way the values reach it differs.

Cases are run together when they share what the kernel takes as arrays: the muscle table (cases
that change a muscle parameter get the table of their parameters, built once per distinct set and
cached, :func:`~pamarm.sim.setup.packed_table`), the drive map, the sensor noise and the compiled
function of a law registered outside pamarm. Each such group is one compiled call.
"""

from __future__ import annotations

import math
import typing
from typing import NamedTuple, Sequence

import numpy as np

from pamarm._jit import NOJIT, call, is_cached, jit
from pamarm.control.laws import LawParams
from pamarm.metrics import METRIC_KEYS, Metrics
from pamarm.models.driver import Driver
from pamarm.sim import signals as S
from pamarm.sim.kernel import simulate_kernel
from pamarm.sim.model import Plant


def _layout(cls) -> tuple[tuple[str, int], ...]:
    """How a named record of numbers is laid out in a row: per field, 'f' (a float), 'i' (an
    integer) or a tuple of n floats, from the record's annotations."""
    out = []
    for name, hint in typing.get_type_hints(cls).items():
        if hint is float:
            out.append(("f", 1))
        elif hint is int:
            out.append(("i", 1))
        elif typing.get_origin(hint) is tuple and all(a is float for a in typing.get_args(hint)):
            out.append(("t", len(typing.get_args(hint))))
        else:  # pragma: no cover (a record of another kind: say so when it is added)
            raise TypeError(f"{cls.__name__}.{name}: {hint} cannot be packed into a row of floats")
    return tuple(out)


def _width(layout) -> int:
    return sum(n for _, n in layout)


def _python_unpacker(cls, layout):
    def unpack(row, start):
        values, j = [], start
        for kind, n in layout:
            if kind == "t":
                values.append(tuple(float(row[j + q]) for q in range(n)))
            elif kind == "i":
                values.append(int(row[j]))
            else:
                values.append(float(row[j]))
            j += n
        return cls(*values)

    return unpack


def _unpacker(cls):
    """``unpack(row, start)``: the record ``cls`` from ``row[start:]`` (compiled, it is written out
    field by field from the record's layout: a record is built without a loop or an array)."""
    layout = _layout(cls)
    unpack = _python_unpacker(cls, layout)
    if not NOJIT:
        from numba.extending import overload

        @overload(unpack, jit_options={"forceinline": True})
        def _compiled(row, start):
            args, j = [], 0
            for kind, n in layout:
                if kind == "t":
                    args.append("(" + "".join(f"row[start + {j + q}], " for q in range(n)) + ")")
                elif kind == "i":
                    args.append(f"int(row[start + {j}])")
                else:
                    args.append(f"row[start + {j}]")
                j += n
            scope = {"cls": cls}
            exec(f"def impl(row, start):\n    return cls({', '.join(args)})\n", scope)
            return scope["impl"]

    return unpack


def _flattener(layout):
    """``flat(record)``: the record's numbers as one list, in its row's order."""
    if all(kind != "t" for kind, _ in layout):
        return list
    kinds = tuple(kind for kind, _ in layout)

    def flat(record) -> list:
        out: list = []
        for value, kind in zip(record, kinds):
            if kind == "t":
                out.extend(value)
            else:
                out.append(value)
        return out

    return flat


_PLANT, _DRIVER, _LAW = _layout(Plant), _layout(Driver), _layout(LawParams)
unpack_plant, unpack_driver, unpack_law = _unpacker(Plant), _unpacker(Driver), _unpacker(LawParams)
_flat_plant, _flat_driver, _flat_law = _flattener(_PLANT), _flattener(_DRIVER), _flattener(_LAW)

#: the float row of a case: plant, drive, law parameters, then the pressures and the task
F_PLANT = 0
F_DRIVER = F_PLANT + _width(_PLANT)
F_LAW = F_DRIVER + _width(_DRIVER)
F_P_INITIAL = F_LAW + _width(_LAW)
F_P_TARGET = F_P_INITIAL + 2
F_TASK = F_P_TARGET + 2
N_FLOATS = F_TASK + 3
#: the integer row of a case
I_LAW, I_SUBSTEPS, I_PERIODS, I_STEPS_PER_PERIOD, I_DELAY, I_SCHEME = range(6)
N_INTS = 6
N_METRICS = len(METRIC_KEYS)
assert Metrics._fields == METRIC_KEYS


@jit
def batch_kernel(floats, ints, table, map_voltage, map_yield, law_fn, noise, out, series_cols, every, status, rows,
                 steps, metrics, series):
    """Run case ``i`` of ``floats``/``ints`` (one row a case, :data:`N_FLOATS`, :data:`N_INTS`) for
    every ``i``, as :func:`~pamarm.sim.kernel.simulate_kernel`; writes its status, rows, steps and
    metrics into ``status[i]``, ``rows[i]``, ``steps[i]``, ``metrics[i]``. ``out``: the row buffer
    every case reuses (no rows: only the metrics are kept); with it, every ``every``-th row of the
    columns ``series_cols`` goes into ``series[i]``."""
    for i in range(floats.shape[0]):
        f = floats[i]
        n = ints[i]
        ring = np.empty((n[I_DELAY] + 1, 2))
        ring[:, 0] = f[F_P_INITIAL]
        ring[:, 1] = f[F_P_INITIAL + 1]
        st, r, s, m = simulate_kernel(unpack_plant(f, F_PLANT), unpack_driver(f, F_DRIVER), n[I_SUBSTEPS], table,
                                      map_voltage, map_yield, n[I_LAW], law_fn, unpack_law(f, F_LAW), noise,
                                      n[I_PERIODS], n[I_STEPS_PER_PERIOD], n[I_DELAY],
                                      (f[F_P_INITIAL], f[F_P_INITIAL + 1]), (f[F_P_TARGET], f[F_P_TARGET + 1]),
                                      n[I_SCHEME], ring, out, (f[F_TASK], f[F_TASK + 1], f[F_TASK + 2]))
        status[i] = st
        rows[i] = r
        steps[i] = s
        metrics[i, 0], metrics[i, 1], metrics[i, 2], metrics[i, 3], metrics[i, 4] = m[0], m[1], m[2], m[3], m[4]
        metrics[i, 5], metrics[i, 6], metrics[i, 7], metrics[i, 8], metrics[i, 9] = m[5], m[6], m[7], m[8], m[9]
        metrics[i, 10], metrics[i, 11], metrics[i, 12], metrics[i, 13] = m[10], m[11], m[12], m[13]
        for c in range(series_cols.shape[0]):
            for k in range(0, r, every):
                series[i, k // every, c] = out[k, series_cols[c]]


_cache_checked = False


def _check_cache() -> None:
    """The compile notice of :mod:`pamarm.sim.setup`, for this kernel (once a process, and not
    again when the single-run kernel's compile was announced already)."""
    global _cache_checked
    if _cache_checked:
        return
    _cache_checked = True
    from pamarm.sim import setup

    if setup.compile_notice is not None and not setup._noticed and not is_cached(batch_kernel):
        setup._noticed = True
        setup.compile_notice()


class BatchRun(NamedTuple):
    """One case of a batch: status code, rows, steps, the metrics (a :class:`~pamarm.metrics.Metrics`)
    and the kept series, one list per signal asked for (every ``every``-th row)."""

    status: int
    rows: int
    steps: int
    metrics: Metrics
    series: dict


def pack(setup) -> tuple[list[float], list[int]]:
    """The float and integer rows of one :class:`~pamarm.sim.setup.Setup`."""
    floats = _flat_plant(setup.plant) + _flat_driver(setup.driver) + _flat_law(setup.law_params)
    floats += [*setup.p_initial, *setup.p_target, *setup.task]
    return floats, [setup.law_id, setup.drive_substeps, setup.n_periods, setup.steps_per_period, setup.delay_periods,
                    setup.scheme]


def _group_key(setup) -> tuple:
    s = setup.rig.sensors
    noisy = not (s.angle_noise == 0.0 and s.force_noise == 0.0 and s.pressure_noise == 0.0)
    return (id(setup.packed_table), setup.map_voltage.tobytes(), setup.map_yield.tobytes(), id(setup.law_fn),
            (s.seed, setup.n_periods) if noisy else None)


def run_setups(setups: Sequence, series: Sequence[str] = (), every: int = 10) -> list[BatchRun]:
    """The runs of ``setups`` (:class:`~pamarm.sim.setup.Setup`, fixed-step integrator), in order,
    with one compiled call per group of cases that share their arrays; ``series``: the signals to
    keep, every ``every``-th control sample (none: the kernel records no rows at all)."""
    _check_cache()
    if every < 1:
        raise ValueError(f"every {every}: expected at least 1")
    groups: dict[tuple, list[int]] = {}
    for i, setup in enumerate(setups):
        groups.setdefault(_group_key(setup), []).append(i)
    cols = np.array([S.INDEX[name] for name in series], dtype=np.int64)
    results: list = [None] * len(setups)
    for members in groups.values():
        first = setups[members[0]]
        packed = [pack(setups[i]) for i in members]
        floats = np.array([p[0] for p in packed], dtype=np.float64)
        ints = np.array([p[1] for p in packed], dtype=np.int64)
        most = int(ints[:, I_PERIODS].max()) + 1
        out = np.empty((most if len(series) else 0, S.N_SIGNALS))
        kept = np.full((len(members), math.ceil(most / every) if len(series) else 0, len(series)), math.nan)
        n = len(members)
        status, rows, steps = np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros(n, np.int64)
        metrics = np.full((n, N_METRICS), math.nan)
        call(batch_kernel, floats, ints, first.packed_table, first.map_voltage, first.map_yield, first.law_fn,
             first.noise(), out, cols, every, status, rows, steps, metrics, kept)
        for j, i in enumerate(members):
            r = int(rows[j])
            results[i] = BatchRun(int(status[j]), r, int(steps[j]), Metrics(*metrics[j].tolist()),
                                  {name: kept[j, :math.ceil(r / every), c].tolist() for c, name in enumerate(series)})
    return results


__all__ = ["BatchRun", "batch_kernel", "pack", "run_setups"]
