"""Parameter studies: grid and random designs over any rig key, run in chunks on local processes,
threads or a Dask cluster, written as one Parquet table, resumable after any interruption.

A sweep is a base rig plus an ordered list of cases; case ``i`` is a set of ``section.key`` values
applied to the base rig with :meth:`Rig.replace`. Cases are grouped into fixed chunks (the chunk
size depends only on the design, never on the number of workers), each chunk is one task, and
each finished chunk is written at once, atomically, as a part file beside the output::

    OUT.parquet.parts/manifest.json     what the sweep is (its fingerprint) and how it is chunked
    OUT.parquet.parts/chunk-000017.parquet

Started again with the same arguments, a sweep skips the chunks whose part files exist; when all
are there, the parts are streamed into ``OUT.parquet`` (atomically) and removed. Every case is
computed by the same deterministic code from its own parameters, so the table does not depend on
the worker count, the executor or on interruptions.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
import hashlib
import itertools
import json
import math
import os
import re
import resource
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from pamarm._version import __version__
from pamarm import metrics as M
from pamarm._interrupt import StopsDeferred
from pamarm._files import FolderLock, TEXT_FILE_LIMIT, atomic_output, read_user_bytes, remove_stale_temporaries
from pamarm._text import excerpt, number_text, parse_float, parse_int, printable
from pamarm.params import (MAX_STEPS_PER_SAMPLE, ParameterError, field_metadata, PamarmError, Rig, coerce_override,
                           rig_from_dict)
from pamarm.params import _validate as validate_fields
from pamarm.sim import signals as S
from pamarm.study.designs import latin_hypercube

MAX_CASES = 10_000_000
#: Bumped whenever the meaning of a row changes within a version (a sweep started by older code
#: must not be resumed into a table of the new kind). 2: every case runs the rig's integrator;
#: 3: the columns carry units.
TABLE_REVISION = 3
DESIGNS = ("lhs", "sobol")
EXECUTORS = ("processes", "threads")
SCHEMA_KEY = b"pamarm.sweep"
CONNECT_TIMEOUT_S = 5  # waiting for a Dask scheduler
MAX_SEED = 2**63 - 1
#: the keys that set what a case costs (steps and memory), checked over the design before it runs
COST_KEYS = ("sim.dt", "sim.duration", "controller.sample_period", "sim.integrator")


class SweepError(PamarmError, RuntimeError):
    """A sweep cannot start or go on (output in use by another sweep, cluster unreachable...)."""


# --- design -------------------------------------------------------------------------------------


def _field_meta(key: str) -> dict:
    meta = field_metadata(key)
    if meta.get("table"):
        raise ParameterError(f"{key}: a table parameter cannot be swept (vary its points with --set instead)")
    return meta


def _kind(meta: dict) -> str:
    if "choices" in meta:
        return "str"
    return "int" if meta.get("integer") else "float"


def _number(key: str, text: str, what: str) -> float:
    try:
        v = parse_float(text)
    except ValueError:
        raise ParameterError(f"{key}: {what} {excerpt(text)} is not a number") from None
    if not math.isfinite(v):
        raise ParameterError(f"{key}: {what} {excerpt(text)} is not finite")
    return v


@dataclass(frozen=True)
class GridAxis:
    """One grid dimension: ``key`` takes each of ``values`` (SI). ``column`` names its column in
    the table (with its unit: the name as typed, e.g. ``theta_alpha_deg``, or ``task.load_n``) and
    ``scale`` converts the column's unit to SI (the table shows ``value / scale``)."""

    key: str
    values: tuple
    column: str | None = None
    scale: float = 1.0


@dataclass(frozen=True)
class SampleRange:
    """One random dimension: ``key`` uniform in [lo, hi] (SI) under the chosen design; ``column``
    and ``scale`` as for :class:`GridAxis`."""

    key: str
    lo: float
    hi: float
    column: str | None = None
    scale: float = 1.0


def parse_param(text: str) -> GridAxis:
    """``KEY=START:STOP:STEP`` (STOP included when the steps reach it) or ``KEY=v1,v2,...``."""
    from pamarm._keys import check_plausible, resolve

    shown = printable(text, 120)
    if "=" not in text:
        raise ParameterError(f"--param {shown}: expected KEY=START:STOP:STEP or KEY=v1,v2,...")
    name, spec = (s.strip() for s in text.split("=", 1))
    typed = resolve(name, f"--param {name}")
    key = typed.key
    meta = _field_meta(key)
    if not spec:
        raise ParameterError(f"--param {shown}: no values")
    if ":" in spec and _kind(meta) != "str":
        parts = spec.split(":")
        if len(parts) != 3:
            raise ParameterError(f"--param {shown}: a range is START:STOP:STEP")
        if _kind(meta) == "int" and all(_is_int(p) for p in parts):  # exact, also beyond 2**53
            start, stop, step = (parse_int(p) for p in parts)
            if step == 0 or (stop - start) * step < 0:
                raise ParameterError(f"--param {shown}: STEP {step} does not lead from {start} to {stop}")
            count = (stop - start) // step + 1
            if count > MAX_CASES:
                raise ParameterError(f"--param {shown}: {count:.3g} values, more than {MAX_CASES:,}")
            raw = [str(start + i * step) for i in range(count)]
        else:
            start, stop, step = (_number(key, p, w) for p, w in zip(parts, ("START", "STOP", "STEP")))
            if step == 0 or (stop - start) * step < 0:
                raise ParameterError(f"--param {shown}: STEP {step:g} does not lead from {start:g} to {stop:g}")
            steps = (stop - start) / step * (1 + 1e-12) + 1e-9
            if not steps < MAX_CASES:  # also an infinite count (STEP 5e-324)
                raise ParameterError(f"--param {shown}: {steps + 1:.3g} values, more than {MAX_CASES:,}")
            raw = [repr(start + i * step) for i in range(math.floor(steps) + 1)]
    else:
        raw = [v.strip() for v in spec.split(",") if v.strip()]
        if not raw:
            raise ParameterError(f"--param {shown}: no values")
    values = []
    for r in raw:
        if _kind(meta) == "str":
            if r not in meta["choices"]:
                raise ParameterError(f"--param {key}={printable(r, 60)} is not one of {', '.join(meta['choices'])}")
            values.append(r)
        else:
            v = coerce_override(key, r)
            if _kind(meta) == "int":
                if not float(v).is_integer():
                    raise ParameterError(f"--param {key}={printable(r, 60)}: expected an integer")
                v = int(v)
            elif typed.scale != 1.0:
                v = v * typed.scale
            values.append(v)
    check_plausible(typed, list(values), f"--param {shown}")
    return GridAxis(key, tuple(values), typed.column(), typed.scale)


def _is_int(text: str) -> bool:
    try:
        parse_int(text)
    except ValueError:
        return False
    return True


def parse_sample(text: str) -> SampleRange:
    """``KEY=LO:HI`` for a numeric key."""
    from pamarm._keys import check_plausible, resolve

    shown = printable(text, 120)
    if "=" not in text:
        raise ParameterError(f"--sample {shown}: expected KEY=LO:HI")
    name, spec = (s.strip() for s in text.split("=", 1))
    typed = resolve(name, f"--sample {name}")
    key = typed.key
    meta = _field_meta(key)
    if _kind(meta) == "str":
        raise ParameterError(f"--sample {key}: a choice ({', '.join(meta['choices'])}) cannot be sampled; use --param")
    parts = spec.split(":")
    if len(parts) != 2:
        raise ParameterError(f"--sample {shown}: expected KEY=LO:HI")
    lo, hi = (_number(key, p, w) for p, w in zip(parts, ("LO", "HI")))
    if not lo < hi:
        raise ParameterError(f"--sample {shown}: LO {lo:g} must be below HI {hi:g}")
    lo, hi = lo * typed.scale, hi * typed.scale
    check_plausible(typed, [lo, hi], f"--sample {shown}")
    return SampleRange(key, lo, hi, typed.column(), typed.scale)


def sample_points(ranges: Sequence[SampleRange], n: int, seed: int, design: str) -> list[tuple]:
    """``n`` points of a Latin hypercube (:func:`pamarm.study.designs.latin_hypercube`) or a
    scrambled Sobol sequence (scipy.stats.qmc), scaled."""
    if design not in DESIGNS:
        raise ParameterError(f"--design {excerpt(design)} is not one of {', '.join(DESIGNS)}")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ParameterError(f"--seed {excerpt(seed)}: expected an integer in [0, {MAX_SEED}]")
    d = len(ranges)
    if design == "lhs":
        u = latin_hypercube(n, d, np.random.default_rng(seed))
    else:
        import warnings

        from scipy.stats import qmc

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # scipy warns when n is not a power of two
            u = qmc.Sobol(d=d, scramble=True, seed=seed).random(n)
    columns = []
    for r, x in zip(ranges, u.T):  # lo + x (hi − lo) elementwise: the same rounding as one by one
        v = (r.lo + x * (r.hi - r.lo)).tolist()
        columns.append([int(round(e)) for e in v] if _kind(_field_meta(r.key)) == "int" else v)
    return list(zip(*columns))


@dataclass
class SweepSpec:
    """A whole study: base rig, the varied keys and the case values, chunking, kept series."""

    rig: Rig
    keys: tuple[str, ...]
    cases: list[tuple]
    chunk_size: int
    series: tuple[str, ...] = ()
    series_every: int = 10
    design: dict = field(default_factory=dict)
    #: (column name with its unit, factor from the column's unit to SI), one per key
    columns: tuple[tuple[str, float], ...] = ()

    def column_names(self) -> tuple[tuple[str, float], ...]:
        """Each varied key's table column and the factor from its unit to SI."""
        if self.columns:
            return self.columns
        from pamarm._keys import resolve

        return tuple((resolve(k).column(), 1.0) for k in self.keys)

    @property
    def n_cases(self) -> int:
        return len(self.cases)

    @property
    def n_chunks(self) -> int:
        return (self.n_cases + self.chunk_size - 1) // self.chunk_size

    def chunk(self, i: int) -> list[tuple[int, tuple]]:
        lo = i * self.chunk_size
        return [(lo + j, c) for j, c in enumerate(self.cases[lo:lo + self.chunk_size])]

    def kinds(self) -> tuple[str, ...]:
        return tuple(_kind(_field_meta(k)) for k in self.keys)

    def describe(self) -> dict:
        """Everything that determines the table (and nothing that does not, like worker counts).

        Computed once per spec (hashing every case is O(cases) and every chunk needs it)."""
        cached = self.__dict__.get("_described")
        if cached is not None and cached[0] == (id(self.cases), len(self.cases), self.chunk_size, self.series, self.series_every):
            return dict(cached[1])
        from pamarm.io.config import rig_to_toml

        described = {
            "pamarm_version": __version__,
            "table_revision": TABLE_REVISION,
            "rig_sha256": hashlib.sha256(rig_to_toml(self.rig).encode()).hexdigest(),
            "keys": list(self.keys),
            "design": self.design,
            "n_cases": self.n_cases,
            "cases_sha256": hashlib.sha256(json.dumps(self.cases).encode()).hexdigest(),
            "chunk_size": self.chunk_size,
            "series": list(self.series),
            "series_every": self.series_every,
            "columns": [list(c) for c in self.column_names()],
        }
        self.__dict__["_described"] = ((id(self.cases), len(self.cases), self.chunk_size, self.series, self.series_every), described)
        return dict(described)

    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.describe(), sort_keys=True).encode()).hexdigest()


#: A chunk's cases take at least this many integration steps (where the design has that many):
#: about 30 ms of the kernel on the 2-core development machine, against a chunk's fixed cost of
#: about 4 ms (its call, its part file written and synced, its table), which with chunks of 1 % of
#: a 1,000-case study was a third of the sweep (docs/performance.md).
MIN_CHUNK_STEPS = 250_000


def default_chunk_size(n_cases: int, steps_per_case: float | None = None) -> int:
    """About 100 chunks, of at most 100 cases, and of at least :data:`MIN_CHUNK_STEPS` steps when
    ``steps_per_case`` (the design's mean) is given: small fixed costs, fine progress and little
    lost on a kill. Depends only on the design, never on the workers (a sweep resumes on any)."""
    size = math.ceil(n_cases / 100)
    if steps_per_case:
        size = max(size, math.ceil(MIN_CHUNK_STEPS / steps_per_case))
    return max(1, min(100, size, n_cases))


def build_spec(rig: Rig, grid: Sequence[GridAxis] = (), samples: Sequence[SampleRange] = (), *, n: int | None = None,
               seed: int = 0, design: str = "lhs", chunk_size: int | None = None, series: Sequence[str] = (),
               series_every: int = 10) -> SweepSpec:
    """The cases of a grid (cartesian product), a random design, or the product of both."""
    keys = [a.key for a in grid] + [r.key for r in samples]
    dup = {k for k in keys if keys.count(k) > 1}
    if dup:
        raise ParameterError(f"{', '.join(sorted(dup))}: varied more than once")
    if n is not None and n < 1:
        raise ParameterError(f"--n {n}: expected at least 1 case")
    if samples and not n:
        raise ParameterError("--sample needs --n, the number of sampled cases")
    if n and not samples:
        raise ParameterError("--n is given but there is no --sample KEY=LO:HI to draw")
    size = math.prod(len(a.values) for a in grid) * (n if samples else 1)
    if not keys:
        raise ParameterError("nothing to sweep: give --param KEY=... and/or --sample KEY=LO:HI with --n")
    if size > MAX_CASES:
        raise ParameterError(f"the design has {number_text(size)} cases, more than {MAX_CASES:,}")
    for name in series:
        if name not in S.NAMES:
            raise ParameterError(f"--series {printable(name, 60)}: unknown signal; known: {', '.join(S.NAMES)}")
    if series_every < 1:
        raise ParameterError(f"--series-every {series_every}: expected at least 1")
    grid_points = list(itertools.product(*(a.values for a in grid)))
    sampled = sample_points(samples, n, seed, design) if samples else [()]
    cases = [g + s for g in grid_points for s in sampled]
    info = {"grid": {a.key: list(a.values) for a in grid}}
    if samples:
        info.update(sample={r.key: [r.lo, r.hi] for r in samples}, n=n, seed=seed, method=design)
    if chunk_size is not None and chunk_size < 1:
        raise ParameterError(f"--chunk-size {chunk_size}: expected at least 1")
    from pamarm._keys import resolve

    columns = tuple((a.column or resolve(a.key).column(), a.scale) for a in (*grid, *samples))
    names = [c for c, _ in columns]
    clash = {c for c in names if names.count(c) > 1}
    if clash:
        raise ParameterError(f"{', '.join(sorted(clash))}: varied more than once")
    if chunk_size is None:
        steps, ok = _case_steps(rig, keys, cases)[-2:]
        chunk_size = default_chunk_size(len(cases), float(steps[ok].mean()) if ok.any() else None)
    return SweepSpec(rig=rig, keys=tuple(keys), cases=cases, chunk_size=chunk_size,
                     series=tuple(series), series_every=series_every, design=info, columns=columns)


# --- running one chunk (in a worker) ------------------------------------------------------------

def _changes(keys: Sequence[str], values: Sequence) -> dict:
    out: dict[str, dict] = {}
    for k, v in zip(keys, values):
        section, name = k.split(".", 1)
        out.setdefault(section, {})[name] = v
    return out


@functools.lru_cache(maxsize=None)
def _fields_alone(section_type: type, names: tuple[str, ...]) -> type:
    """A dataclass of just the fields ``names`` of a parameter section (same metadata), so that
    the parameter sets' own checks can validate them alone."""
    fields_ = {f.name: f for f in dataclasses.fields(section_type)}
    return dataclasses.make_dataclass(f"{section_type.__name__}Fields",
                                      [(n, fields_[n].type, dataclasses.field(metadata=fields_[n].metadata))
                                       for n in names], namespace={"SECTION": section_type.SECTION})


def case_rig(rig: Rig, changes: dict) -> Rig:
    """``rig.replace(**changes)``, validating only the changed fields (by the parameter sets' own
    field checks), the changed sections' and the rig's cross-checks: the unchanged fields are valid
    already, and checking every field of every changed section again took a third of a case."""
    new = copy.copy(rig)
    for name, fields_ in changes.items():
        values = _fields_alone(type(getattr(rig, name)), tuple(fields_))(**fields_)
        validate_fields(values)
        section = copy.copy(getattr(rig, name))
        for key in fields_:
            object.__setattr__(section, key, getattr(values, key))
        section._check()
        object.__setattr__(new, name, section)
    new._check()
    return new


def _blank_row(series: Sequence[str]) -> dict:
    row: dict[str, Any] = {k: math.nan for k in M.METRIC_KEYS}
    row.update(status="ok", message="", steps=0)
    for name in series:
        row[f"series_{name}"] = None
    return row


def _failed(row: dict, exc: Exception) -> None:
    if isinstance(exc, PamarmError):
        row.update(status="invalid", message=str(exc))
    else:  # a bug must not lose the other cases; it is recorded with its type
        row.update(status="error", message=f"{type(exc).__name__}: {exc}")


def _finish(row: dict, rig: Rig, status: int, rows: int, steps: int, metrics: dict, series: dict) -> None:
    from pamarm.sim.status import Status

    st = Status(status)
    row["steps"] = steps
    if st is Status.OK:
        row.update(metrics)
    else:
        t = max(rows - 1, 0) * rig.controller.sample_period
        row.update(status=st.name.lower(), message=f"simulation stopped at t = {t:.4f} s: {st.message}")
    for name, values in series.items():
        row[f"series_{name}"] = values


def _run_alone(rig: Rig, series: Sequence[str], series_every: int) -> dict:
    """(status, rows, steps, metrics, series) of one case by :func:`pamarm.sim.engine.run` (the
    reference integrator, or a case to isolate after a failed batch)."""
    from pamarm.sim.engine import run

    samples = int(round(rig.sim.duration / rig.controller.sample_period)) + 1 if series else 0
    status, rows, steps, data, metrics = run(rig, out=np.empty((samples, S.N_SIGNALS)))
    return status, rows, steps, metrics, {n: data[:rows:series_every, S.INDEX[n]].tolist() for n in series}


def run_cases(rig: Rig, keys: Sequence[str], cases: Sequence[Sequence], series: Sequence[str] = (),
              series_every: int = 10) -> list[dict]:
    """The rows (metrics, status, message, steps, kept series) of ``cases`` (values of ``keys``)
    on ``rig``; never raises for a bad case.

    Each case is validated and set up as :func:`pamarm.sim.engine.simulate` does it, then the
    fixed-step cases run together through the batch kernel (:mod:`pamarm.sim.batch`: one compiled
    call, results bit for bit those of running them one by one); the kernel scores each run as it
    goes and records rows only for the series asked for."""
    from pamarm.sim.batch import run_setups
    from pamarm.sim.setup import Setup

    out = [_blank_row(series) for _ in cases]
    rigs: list = [None] * len(cases)
    batch: list[int] = []
    setups = []
    for i, values in enumerate(cases):
        try:
            rigs[i] = case_rig(rig, _changes(keys, values))
            if rigs[i].sim.integrator == "reference":
                _finish(out[i], rigs[i], *_run_alone(rigs[i], series, series_every))
            else:
                setups.append(Setup(rigs[i]))
                batch.append(i)
        except Exception as exc:
            _failed(out[i], exc)
    try:
        runs = run_setups(setups, series, series_every)
    except Exception:  # isolate the case that fails, keep the others
        runs = None
    for j, i in enumerate(batch):
        try:
            if runs is None:
                _finish(out[i], rigs[i], *_run_alone(rigs[i], series, series_every))
            else:
                r = runs[j]
                _finish(out[i], rigs[i], r.status, r.rows, r.steps, r.metrics._asdict(), r.series)
        except Exception as exc:
            _failed(out[i], exc)
    return out


def run_case(rig: Rig, keys: Sequence[str], values: Sequence, series: Sequence[str] = (), series_every: int = 10) -> dict:
    """One case: metrics, status and message (never raises for a bad case)."""
    return run_cases(rig, keys, [values], series, series_every)[0]


def _peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux reports KiB


_RIG: list = []  # (fingerprint, rig) of the last sweep this worker ran


def _chunk_rig(task: dict) -> Rig:
    """The base rig of a chunk's sweep, read (and validated) once per worker and sweep."""
    fp = task.get("fingerprint")
    if fp is not None and _RIG and _RIG[0] == fp:
        return _RIG[1]
    rig = rig_from_dict(task["rig"])
    if fp is not None:
        _RIG[:] = [fp, rig]
    return rig


def run_chunk(task: dict) -> dict:
    """Run the cases of one chunk; returns the rows as columns plus the worker's identity, its peak
    memory and the time the cases took (``busy_s``). ``task``: rig (as a dict), keys, cases
    [(index, values)], series, series_every, and the sweep's fingerprint (optional: the rig is then
    read once per worker)."""
    rig = _chunk_rig(task)
    start = time.perf_counter()
    rows = run_cases(rig, task["keys"], [values for _, values in task["cases"]], task["series"], task["series_every"])
    busy = time.perf_counter() - start
    return {
        "chunk": task["chunk"],
        "case": [i for i, _ in task["cases"]],
        "values": [list(v) for _, v in task["cases"]],
        "rows": rows,
        "worker": f"{os.uname().nodename}:{os.getpid()}",
        "peak_rss": _peak_rss_bytes(),
        "busy_s": busy,
    }


# --- tables -------------------------------------------------------------------------------------


def _schema(spec: SweepSpec):
    """The table's schema (built once per spec: every chunk's table needs it)."""
    key = (id(spec.cases), len(spec.cases), spec.chunk_size, spec.series, spec.series_every)
    cached = spec.__dict__.get("_schema")
    if cached is not None and cached[0] == key:
        return cached[1]
    schema = _build_schema(spec)
    spec.__dict__["_schema"] = (key, schema)
    return schema


def _build_schema(spec: SweepSpec):
    import pyarrow as pa

    types = {"float": pa.float64(), "int": pa.int64(), "str": pa.string()}
    cols = [pa.field("case", pa.int64())]
    cols += [pa.field(c, types[kind]) for (c, _), kind in zip(spec.column_names(), spec.kinds())]
    cols += [pa.field("status", pa.string()), pa.field("message", pa.string()), pa.field("steps", pa.int64())]
    cols += [pa.field(k, pa.float64()) for k in M.METRIC_KEYS]
    cols += [pa.field(series_column(n), pa.list_(pa.float64())) for n in spec.series]
    meta = dict(spec.describe(), fingerprint=spec.fingerprint(),
                series_interval_s=spec.rig.controller.sample_period * spec.series_every if spec.series else None)
    return pa.schema(cols, metadata={SCHEMA_KEY: json.dumps(meta, sort_keys=True).encode()})


def chunk_table(spec: SweepSpec, result: dict):
    import pyarrow as pa

    schema = _schema(spec)
    data: dict[str, list] = {"case": result["case"]}
    for j, ((column, scale), kind) in enumerate(zip(spec.column_names(), spec.kinds())):
        data[column] = [v[j] / scale if kind == "float" and scale != 1.0 else v[j] for v in result["values"]]
    for name in spec.series:
        data[series_column(name)] = [r[f"series_{name}"] for r in result["rows"]]
    for name in schema.names:
        if name not in data:
            data[name] = [r[name] for r in result["rows"]]
    return pa.Table.from_arrays([arrow_array(data[f.name], f.type) for f in schema], schema=schema)


def arrow_array(values: list, kind):
    """The Arrow array of ``values`` (a list; None is null) of type ``kind``: float64, int64,
    string, or a list of float64, built from NumPy buffers. ``pyarrow.array`` would give the same
    array, but its first call in a process imports pandas to check for pandas objects (0.2-0.4 s,
    more than a small sweep's compute)."""
    import pyarrow as pa

    n = len(values)
    valid = np.fromiter((v is not None for v in values), dtype=bool, count=n)
    nulls = n - int(valid.sum())
    bitmap = pa.py_buffer(np.packbits(valid, bitorder="little")) if nulls else None
    if pa.types.is_float64(kind) or pa.types.is_int64(kind):
        dtype = np.float64 if pa.types.is_float64(kind) else np.int64
        data = np.fromiter((0 if v is None else v for v in values), dtype=dtype, count=n)
        return pa.Array.from_buffers(kind, n, [bitmap, pa.py_buffer(data)], null_count=nulls)
    if pa.types.is_string(kind):
        encoded = [b"" if v is None else str(v).encode() for v in values]
        offsets = _offsets(encoded)
        return pa.Array.from_buffers(kind, n, [bitmap, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))],
                                     null_count=nulls)
    if pa.types.is_list(kind) and pa.types.is_float64(kind.value_type):
        lists = [() if v is None else v for v in values]
        offsets = _offsets(lists)
        child = np.fromiter((x for v in lists for x in v), dtype=np.float64, count=int(offsets[-1]))
        return pa.Array.from_buffers(kind, n, [bitmap, pa.py_buffer(offsets)], null_count=nulls,
                                     children=[pa.Array.from_buffers(pa.float64(), len(child),
                                                                     [None, pa.py_buffer(child)])])
    raise TypeError(f"arrow_array: no buffers for type {kind}")


def _offsets(items: list):
    """Arrow's int32 offsets of variable-length ``items``: 0, then the running sum of their lengths."""
    offsets = np.zeros(len(items) + 1, dtype=np.int32)
    np.cumsum([len(v) for v in items], out=offsets[1:])
    return offsets


def series_column(name: str) -> str:
    """The table column of a kept signal: ``series_theta_rad`` (SI, with its unit)."""
    from pamarm._keys import unit_suffix

    unit = S.UNITS[name]
    return f"series_{name}" + (f"_{unit_suffix(unit)}" if unit else "")


def read_fingerprint(path: Path) -> str | None:
    import pyarrow.parquet as pq

    try:
        meta = pq.read_schema(path).metadata or {}
        return json.loads(meta[SCHEMA_KEY]).get("fingerprint")
    except Exception:
        return None


# --- the driver ---------------------------------------------------------------------------------


@dataclass
class SweepReport:
    out: str
    cases: int
    ok: int
    failed: int
    resumed_cases: int
    computed_cases: int
    seconds: float
    runs_per_s: float
    peak_mb: float
    workers: int
    executor: str
    chunks: int
    status_counts: dict
    cpu_s: float = 0.0  # CPU time of this process and its local workers (not of Dask workers)
    # the rate once every worker has returned its first chunk: the cases of the later chunks over the
    # time from then to the last one's result (no process start, pool or first imports in it); 0 for a
    # sweep of fewer chunks than workers + 1 (on a Dask cluster: its workers when the sweep starts)
    steady_runs_per_s: float = 0.0
    # the workers' time running cases (each chunk's, as its worker timed it) and its share of the
    # workers' time over the sweep, busy_s / (workers x seconds): well below 1, the workers waited (for
    # their start, for the last chunks, for a busy sweep process or a slow network to a cluster)
    busy_s: float = 0.0
    utilization: float = 0.0

    def as_dict(self) -> dict:
        return dict(self.__dict__)


def parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _atomic_parquet(table, path: Path) -> None:
    import pyarrow.parquet as pq

    with atomic_output(path) as tmp:
        pq.write_table(table, tmp)


def _chunk_path(parts: Path, i: int) -> Path:
    return parts / f"chunk-{i:06d}.parquet"


def _prepare(spec: SweepSpec, out: Path, parts: Path, overwrite: bool) -> set[int]:
    """Reopen (or start) the locked parts folder; returns the chunks already done."""
    from pamarm.io.output import atomic_write_text

    fp = spec.fingerprint()
    manifest = parts / "manifest.json"
    if overwrite:
        for p in [*parts.glob("chunk-*.parquet"), manifest]:
            p.unlink(missing_ok=True)
    elif manifest.exists():
        try:
            old = json.loads(read_user_bytes(manifest, str(manifest), "manifest", ValueError,
                                             limit=TEXT_FILE_LIMIT)).get("fingerprint")
        except (OSError, ValueError, AttributeError):
            old = None
        if old is not None and old != fp:
            raise SweepError(f"--out {out}: {parts} holds an unfinished sweep with other arguments; run that "
                             f"sweep again to finish it, or pass --overwrite to discard it")
        if old is None:  # unreadable: the part files carry the fingerprint too, rewrite the manifest
            manifest.unlink(missing_ok=True)
    try:
        if not manifest.exists():
            atomic_write_text(manifest, json.dumps(dict(spec.describe(), fingerprint=fp), indent=2) + "\n")
    except OSError as exc:
        raise SweepError(f"--out {out}: cannot write {parts} ({exc.strerror or exc})") from None
    done = set()
    for p in parts.glob("chunk-*.parquet"):
        try:
            i = int(p.stem.split("-")[1])
        except ValueError:
            continue
        if i < spec.n_chunks and read_fingerprint(p) == fp:
            done.add(i)
    return done


#: The chunk tables of a run kept in memory for the final table, up to this many bytes (the rest
#: are read back from their part files), and the rows of the final table's row groups.
KEPT_TABLE_BYTES = 64 * 2**20
ROW_GROUP_ROWS = 65536


def _assemble(spec: SweepSpec, out: Path, parts: Path, kept: dict | None = None) -> dict:
    """Stream the chunks, in case order, into ``out`` (atomically); return the status counts.
    ``kept``: chunk tables of this run still in memory (the others are read from the part files).
    Chunks are gathered into row groups of about :data:`ROW_GROUP_ROWS` rows (a row group per
    small chunk made writing the table cost more than reading it)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = _schema(spec)
    kept = kept or {}
    counts: dict[str, int] = {}
    with atomic_output(out) as tmp, pq.ParquetWriter(tmp, schema) as writer:
        group: list = []
        rows = 0
        for i in range(spec.n_chunks):
            t = kept.get(i)
            if t is None:
                t = pq.read_table(_chunk_path(parts, i)).replace_schema_metadata(schema.metadata)
            for s in t.column("status").to_pylist():
                counts[s] = counts.get(s, 0) + 1
            group.append(t)
            rows += t.num_rows
            if rows >= ROW_GROUP_ROWS or i == spec.n_chunks - 1:
                writer.write_table(pa.concat_tables(group), row_group_size=max(rows, 1))
                group, rows = [], 0
    shutil.rmtree(parts, ignore_errors=True)
    return counts


def _status_counts(path: Path) -> dict:
    import pyarrow.parquet as pq

    counts: dict[str, int] = {}
    for s in pq.read_table(path, columns=["status"]).column("status").to_pylist():
        counts[s] = counts.get(s, 0) + 1
    return counts


def _cpu_seconds() -> float:
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def local_workers(requested: int | None) -> int:
    """The local worker count: ``requested`` (default: all usable cores), at most the usable cores
    (the cases are CPU-bound: more workers than cores only add memory and switching)."""
    cores = default_workers()
    if requested is None:
        return cores
    if isinstance(requested, bool) or not isinstance(requested, int) or requested < 1:
        raise ParameterError(f"--workers {excerpt(requested)}: expected at least 1")
    return min(requested, cores)


#: How often a worker checks that the sweep process is still there (where the system cannot
#: kill it on the parent's death itself).
PARENT_POLL_S = 0.5


def _worker_init(parent: int | None = None) -> None:
    """A worker exits when the sweep process dies, however it dies (``kill -9`` too): Linux kills
    it at once (``PR_SET_PDEATHSIG``); elsewhere, and as a second line, a thread polls the parent.
    Ctrl-C is for the sweep process, which stops the pool and keeps the finished chunks (until
    here, a worker has the handlers that only record a stop, :func:`_fork_workers`)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the sweep command's handler, inherited by the fork
    if parent is None:
        return
    _die_with_parent(parent)


def _die_with_parent(parent: int) -> None:
    import signal

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before the signal was set
        os._exit(1)

    def watch():
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="pamarm-parent-watch", daemon=True).start()


def _fork_workers(pool) -> None:
    """Fork every worker of the process ``pool`` now, with the stop signals deferred
    (:class:`~pamarm._interrupt.StopsDeferred`): a pool forks all its workers at its first task,
    in the thread that submits it (the task here does nothing). A Ctrl-C in the fork otherwise
    could leave a worker the pool did not know (it waited for work for ever, and this process for
    it at its exit), be swallowed by the fork's callbacks (the sweep ran on to its end), or reach
    a worker before it ignored Ctrl-C (a traceback and a broken pool). Deferred, it is raised
    here once the fork is done."""
    with StopsDeferred():
        pool.submit(int)


@contextlib.contextmanager
def executor_pool(workers: int, executor: str = "processes", *, hint: str = ""):
    """The local executor of sweeps (and of compare and tune, :mod:`pamarm.study.parallel`), shut
    down when the block ends: ``workers`` forked processes that exit with this one and leave Ctrl-C
    to it, or threads around the GIL-free kernel. A worker process that dies (a broken pool) is a
    :class:`SweepError` out of the block, its message followed by ``hint``.

    Before the pool's imports and its fork, the garbage collector's objects are frozen
    (:func:`gc.freeze`) until the pool is shut down, unless they are frozen already (the ``pamarm``
    command freezes them once its parser is built): the pool's imports allocated enough to start a
    full collection of every object in the process just before the fork (50 ms before a sweep's
    first chunk), and a forked worker's own full collections would walk, and so copy page by page,
    every object it inherited."""
    if executor not in EXECUTORS:
        raise ParameterError(f"--executor {excerpt(executor)} is not one of {', '.join(EXECUTORS)}")
    if executor == "threads":
        from concurrent.futures import ThreadPoolExecutor

        threads = ThreadPoolExecutor(max_workers=workers)
        try:
            yield threads
        finally:
            threads.shutdown(wait=True, cancel_futures=True)
        return
    import gc

    # frozen before the pool's imports, whose allocations would start a full collection here
    frozen = hasattr(os, "fork") and gc.get_freeze_count() == 0  # not ours to undo otherwise
    if frozen:
        gc.freeze()
    try:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        from concurrent.futures.process import BrokenProcessPool

        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                                   initargs=(os.getpid(),))
        try:
            if ctx.get_start_method() == "fork":
                _fork_workers(pool)
            yield pool
        except BrokenProcessPool:
            died = "a worker process died (out of memory or killed?)"
            raise SweepError(f"{died}; {hint}" if hint else died) from None
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
    finally:
        if frozen:
            gc.unfreeze()


#: how often a process that waits for its pool's results looks for a deferred stop signal [s]
STOP_POLL_S = 0.2


def as_finished(futures) -> Iterable:
    """The ``futures`` as they finish (as :func:`concurrent.futures.as_completed`), waited for
    with the stop signals deferred (:class:`~pamarm._interrupt.StopsDeferred`) and taken between
    two waits, at least every :data:`STOP_POLL_S`: a Ctrl-C is never raised inside the pool's code
    while it holds a lock of its queues or futures (which left the pool's manager thread, and the
    shut-down that joins it, waiting for ever). Nothing is deferred while the caller has a future:
    a caller that stops iterating (an error) leaves the handlers as they were."""
    import concurrent.futures as cf

    pending = set(futures)
    while pending:
        finished = cf.as_completed(pending, timeout=STOP_POLL_S)  # a generator: it waits in next()
        while True:
            with StopsDeferred():
                try:
                    f = next(finished, None)
                except cf.TimeoutError:
                    f = None
            if f is None:
                break
            pending.discard(f)
            yield f


def submit_all(pool, fn, calls) -> list:
    """``pool.submit(fn, *args)`` for each ``args`` of ``calls``, in order, with the stop signals
    deferred over the submits (:class:`~pamarm._interrupt.StopsDeferred`), for the reason given in
    :func:`as_finished`: a stop is raised once every task is handed over, never inside a submit."""
    with StopsDeferred():
        return [pool.submit(fn, *args) for args in calls]


def _local_results(tasks: list[dict], workers: int, executor: str) -> Iterable[dict]:
    if workers <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield run_chunk(t)
        return
    with executor_pool(workers, executor, hint="the finished chunks are kept: run the same command again to "
                       "resume") as pool:
        for f in as_finished(submit_all(pool, run_chunk, ((t,) for t in tasks))):
            yield f.result()


_SCHEDULER = re.compile(r"(?:(tcp|tls|inproc|ucx|ws|wss)://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+)(?::([0-9]{1,5}))?")


def check_scheduler(address: str) -> str:
    """A Dask scheduler address, ``[PROTOCOL://]HOST:PORT`` (checked before anything is written)."""
    m = _SCHEDULER.fullmatch(address)
    if not m or (m.group(1) in (None, "tcp", "tls", "ws", "wss") and not m.group(3)) or int(m.group(3) or 0) > 65535:
        raise ParameterError(f"--scheduler {excerpt(address)}: expected a Dask scheduler address "
                             f"[PROTOCOL://]HOST:PORT, e.g. tcp://10.0.0.5:8786")
    return address


def _dask_client(scheduler: str):
    try:
        from dask.distributed import Client
    except ImportError:
        raise SweepError("--scheduler needs dask.distributed: pip install 'pamarm[distributed]'") from None
    try:
        return Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f"--scheduler {excerpt(scheduler)}: cannot connect ({printable(str(exc), 200)})") from None


def _cluster_workers(client) -> int:
    """The number of workers of a Dask cluster as its scheduler reports them (1 if it does not)."""
    try:
        return max(len(client.scheduler_info().get("workers", {})), 1)
    except Exception:  # the report is for the steady rate only: never fail a sweep over it
        return 1


def _dask_results(client, tasks: list[dict], scheduler: str, fingerprint: str) -> Iterable[dict]:
    from dask.distributed import as_completed

    try:
        futures = [client.submit(run_chunk, t, key=f"pamarm-sweep-{fingerprint[:12]}-{t['chunk']}", pure=False)
                   for t in tasks]
        for f in as_completed(futures):
            try:
                res = f.result()
            except Exception as exc:  # a lost worker (KilledWorker) or a broken environment on a worker
                raise SweepError(f"--scheduler {scheduler}: a chunk failed on the cluster ({type(exc).__name__}: "
                                 f"{printable(str(exc), 200)}); the finished chunks are kept: run the same command "
                                 f"again to resume") from None
            yield res
    finally:
        client.close()


def _case_steps(rig: Rig, keys: Sequence[str], cases: Sequence[Sequence]):
    """What each case of a design costs, by the keys that set it (:data:`COST_KEYS`): (the index of
    each such key among ``keys``, the values of every cost key a case (one entry for all cases when
    no key varies them), control samples, integration steps (the reference integrator's in the
    fixed-step units of :mod:`pamarm.cost`), and whether the case's step is valid at all)."""
    from pamarm import cost as C

    base = {"sim.dt": rig.sim.dt, "sim.duration": rig.sim.duration,
            "controller.sample_period": rig.controller.sample_period, "sim.integrator": rig.sim.integrator}
    idx = {k: list(keys).index(k) for k in COST_KEYS if k in keys}
    n = len(cases) if idx else 1
    col = {k: (np.array([c[idx[k]] for c in cases]) if k in idx else np.full(n, base[k])) for k in COST_KEYS}
    dt, period, duration = (col[k].astype(float) for k in ("sim.dt", "controller.sample_period", "sim.duration"))
    with np.errstate(all="ignore"):
        per_sample = np.round(period / dt)
        ok = np.isfinite(per_sample) & (dt > 0) & (period > 0) & (per_sample <= MAX_STEPS_PER_SAMPLE)
        samples = np.round(duration / period)
        reference = col["sim.integrator"] == "reference"
        steps = np.where(reference, C.REFERENCE_STEPS_PER_SAMPLE, per_sample) * samples
    return idx, col, samples, steps, ok


def check_sweep_cost(spec: SweepSpec, at_once: int = 1, *, allow_large: bool = False):
    """Refuse (:class:`pamarm.cost.CostError`) a sweep whose costliest case needs more steps or,
    with ``at_once`` cases in memory together, more memory than the limits of
    :mod:`pamarm.cost`, before any case runs. Cases whose step is invalid anyway (they are
    recorded as invalid) are not counted."""
    from pamarm import cost as C

    rig = spec.rig
    idx, col, samples, steps, ok = _case_steps(rig, spec.keys, spec.cases)
    dt, period, duration = (col[k].astype(float) for k in ("sim.dt", "controller.sample_period", "sim.duration"))
    if not ok.any():
        return None
    noisy = bool(rig.sensors.angle_noise or rig.sensors.force_noise or rig.sensors.pressure_noise)

    def check(i: int, extra_bytes: int = 0, runs: int = 1):
        c = C.cost_of(dt[i], period[i], duration[i], str(col["sim.integrator"][i]), noisy)
        c = dataclasses.replace(c, memory_bytes=c.memory_bytes + extra_bytes)
        if idx:
            detail = ", ".join(f"{k} = {number_text(spec.cases[i][j])}" for k, j in idx.items())
            return C.check_cost(c, allow_large=allow_large, at_once=runs, what=f"case {i} of the sweep", detail=detail)
        return C.check_cost(c, allow_large=allow_large, at_once=runs, what="each case of the sweep",
                            detail=C.describe(rig))

    check(int(np.argmax(np.where(ok, steps, -1.0))))  # the most steps
    big = int(np.argmax(np.where(ok, samples, -1.0)))  # the most memory, in every worker at once
    kept = int(samples[big] // spec.series_every + 1) * len(spec.series) * 32 * spec.chunk_size  # Python floats
    return check(big, kept, at_once)


def _clean_temporaries(out: Path, parts: Path) -> None:
    """With the lock held: the temporaries of killed runs, beside the table and among the parts."""
    remove_stale_temporaries(out.parent, [out.name], any_owner=True)
    for p in parts.glob(".*.tmp"):
        p.unlink(missing_ok=True)


def run_sweep(spec: SweepSpec, out: str | Path, *, workers: int | None = None, executor: str = "processes",
              scheduler: str | None = None, overwrite: bool = False, allow_large: bool = False,
              progress: Callable[[int, int, int], Any] | None = None) -> SweepReport:
    """Run (or finish) the sweep ``spec`` into the Parquet file ``out``.

    ``workers``: local worker count (default: all usable cores, and never more); ``executor``:
    ``"processes"`` or ``"threads"`` (the kernel runs without the GIL); ``scheduler``: a Dask
    scheduler address such as ``tcp://host:8786`` (then workers/executor are the cluster's).
    ``progress(done, total, resumed)`` is called as chunks finish. The sweep holds a lock on
    ``OUT.parts`` while it runs: a second sweep into the same ``out`` is refused at once, naming
    the process that holds it. Worker processes exit when this process dies.
    """
    if executor not in EXECUTORS:
        raise ParameterError(f"--executor {excerpt(executor)} is not one of {', '.join(EXECUTORS)}")
    workers = local_workers(workers)
    if scheduler is not None:
        check_scheduler(scheduler)
    check_sweep_cost(spec, 1 if scheduler else workers, allow_large=allow_large)
    out = Path(out)
    if out.exists() and not out.is_file():
        raise SweepError(f"--out {out}: is {'a directory' if out.is_dir() else 'not a regular file'}, expected a "
                         f".parquet file name")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SweepError(f"--out {out}: cannot create the folder ({exc.strerror})") from None
    parts = parts_dir(out)
    created = not parts.exists()
    lock = FolderLock(parts, f"--out {out}", create=True)
    try:
        lock.acquire()
    except OSError as exc:
        if isinstance(exc, PamarmError):
            raise
        raise SweepError(f"--out {out}: cannot create {parts.name} ({exc.strerror or exc})") from None
    try:
        return _run_locked(spec, out, parts, workers, executor, scheduler, overwrite, progress)
    except BaseException:
        if created and not any(parts.glob("chunk-*.parquet")):  # nothing of this run to resume
            shutil.rmtree(parts, ignore_errors=True)
        raise
    finally:
        lock.release()


def _run_locked(spec, out, parts, workers, executor, scheduler, overwrite, progress) -> SweepReport:
    fp = spec.fingerprint()
    start = time.perf_counter()
    cpu0 = _cpu_seconds()
    _clean_temporaries(out, parts)
    if out.is_file() and not overwrite:
        if read_fingerprint(out) == fp:  # finished before: nothing to do
            shutil.rmtree(parts, ignore_errors=True)
            counts = _status_counts(out)
            if progress:
                progress(spec.n_cases, spec.n_cases, spec.n_cases)
            return SweepReport(str(out), spec.n_cases, counts.get("ok", 0), spec.n_cases - counts.get("ok", 0),
                               spec.n_cases, 0, 0.0, 0.0, _peak_rss_bytes() / 2**20, workers,
                               "dask" if scheduler else executor, spec.n_chunks, counts)
        raise SweepError(f"--out {out}: exists and holds another table; pass --overwrite to replace it")
    client = _dask_client(scheduler) if scheduler else None  # before the parts: an unreachable cluster leaves nothing
    done = _prepare(spec, out, parts, overwrite)
    resumed = sum(len(spec.chunk(i)) for i in done)
    rig_dict = spec.rig.to_dict()
    tasks = [{"chunk": i, "fingerprint": fp, "rig": rig_dict, "keys": list(spec.keys), "cases": spec.chunk(i),
              "series": list(spec.series), "series_every": spec.series_every}
             for i in range(spec.n_chunks) if i not in done]
    results = _dask_results(client, tasks, scheduler, fp) if client else _local_results(tasks, workers, executor)
    finished = resumed
    worker_peaks: dict[str, int] = {}
    kept: dict = {}  # this run's chunk tables, for the final table without reading them back
    kept_bytes = 0
    if progress:
        progress(finished, spec.n_cases, resumed)
    first_chunks = _cluster_workers(client) if client else workers  # the chunks before every worker is busy
    arrived, steady_cases, steady_start, steady_end = 0, 0, 0.0, 0.0
    busy = 0.0
    seen: set[str] = set()  # the workers that returned chunks
    # closed however the loop ends: a caller's error (its traceback holds this frame) must not keep
    # the pool, its workers and the results' generator alive
    with contextlib.closing(results):
        for res in results:
            arrived += 1
            busy += res.get("busy_s", 0.0)  # a result of an older worker (a Dask cluster's) may lack it
            seen.add(res["worker"])
            if arrived == first_chunks:
                steady_start = time.perf_counter()
            elif arrived > first_chunks:
                steady_end = time.perf_counter()
                steady_cases += len(res["case"])
            table = chunk_table(spec, res)
            _atomic_parquet(table, _chunk_path(parts, res["chunk"]))
            if kept_bytes + table.nbytes <= KEPT_TABLE_BYTES:
                kept[res["chunk"]] = table
                kept_bytes += table.nbytes
            if res["worker"] != f"{os.uname().nodename}:{os.getpid()}":
                worker_peaks[res["worker"]] = max(worker_peaks.get(res["worker"], 0), res["peak_rss"])
            finished += len(res["case"])
            if progress:
                progress(finished, spec.n_cases, resumed)
    counts = _assemble(spec, out, parts, kept)
    seconds = time.perf_counter() - start
    computed = spec.n_cases - resumed
    peak = _peak_rss_bytes() + sum(worker_peaks.values())
    n_workers = len(seen) if scheduler else workers
    return SweepReport(
        out=str(out), cases=spec.n_cases, ok=counts.get("ok", 0), failed=spec.n_cases - counts.get("ok", 0),
        resumed_cases=resumed, computed_cases=computed, seconds=seconds,
        runs_per_s=computed / seconds if seconds > 0 else 0.0, peak_mb=peak / 2**20,
        workers=n_workers, executor="dask" if scheduler else executor,
        chunks=spec.n_chunks, status_counts=counts, cpu_s=_cpu_seconds() - cpu0,
        steady_runs_per_s=steady_cases / (steady_end - steady_start) if steady_cases and steady_end > steady_start else 0.0,
        busy_s=busy, utilization=min(busy / (n_workers * seconds), 1.0) if busy and seconds > 0 else 0.0,
    )
