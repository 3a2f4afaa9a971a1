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

import copy
import dataclasses
import functools
import hashlib
import itertools
import json
import math
import os
import resource
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

import pamarm
from pamarm import metrics as M
from pamarm._files import atomic_output
from pamarm.params import ParameterError, field_metadata, PamarmError, Rig, coerce_override, rig_from_dict
from pamarm.params import _validate as validate_fields
from pamarm.sim import signals as S

MAX_CASES = 10_000_000
#: Bumped whenever the meaning of a row changes within a version (a sweep started by older code
#: must not be resumed into a table of the new kind). 2: every case runs the rig's integrator.
TABLE_REVISION = 2
DESIGNS = ("lhs", "sobol")
EXECUTORS = ("processes", "threads")
SCHEMA_KEY = b"pamarm.sweep"
CONNECT_TIMEOUT_S = 5  # waiting for a Dask scheduler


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
        v = float(text)
    except ValueError:
        raise ParameterError(f"{key}: {what} {text!r} is not a number") from None
    if not math.isfinite(v):
        raise ParameterError(f"{key}: {what} {text!r} is not finite")
    return v


@dataclass(frozen=True)
class GridAxis:
    """One grid dimension: ``key`` takes each of ``values`` (SI)."""

    key: str
    values: tuple


@dataclass(frozen=True)
class SampleRange:
    """One random dimension: ``key`` uniform in [lo, hi] (SI) under the chosen design."""

    key: str
    lo: float
    hi: float


def parse_param(text: str) -> GridAxis:
    """``KEY=START:STOP:STEP`` (STOP included when the steps reach it) or ``KEY=v1,v2,...``."""
    if "=" not in text:
        raise ParameterError(f"--param {text}: expected KEY=START:STOP:STEP or KEY=v1,v2,...")
    key, spec = (s.strip() for s in text.split("=", 1))
    meta = _field_meta(key)
    if not spec:
        raise ParameterError(f"--param {text}: no values")
    if ":" in spec and _kind(meta) != "str":
        parts = spec.split(":")
        if len(parts) != 3:
            raise ParameterError(f"--param {text}: a range is START:STOP:STEP")
        start, stop, step = (_number(key, p, w) for p, w in zip(parts, ("START", "STOP", "STEP")))
        if step == 0 or (stop - start) * step < 0:
            raise ParameterError(f"--param {text}: STEP {step:g} does not lead from {start:g} to {stop:g}")
        count = int(math.floor((stop - start) / step * (1 + 1e-12) + 1e-9)) + 1
        if count > MAX_CASES:
            raise ParameterError(f"--param {text}: {count} values, more than {MAX_CASES}")
        raw = [repr(start + i * step) for i in range(count)]
    else:
        raw = [v.strip() for v in spec.split(",") if v.strip()]
        if not raw:
            raise ParameterError(f"--param {text}: no values")
    values = []
    for r in raw:
        if _kind(meta) == "str":
            if r not in meta["choices"]:
                raise ParameterError(f"--param {key}={r} is not one of {', '.join(meta['choices'])}")
            values.append(r)
        else:
            v = coerce_override(key, r)
            if _kind(meta) == "int":
                if not float(v).is_integer():
                    raise ParameterError(f"--param {key}={r}: expected an integer")
                v = int(v)
            values.append(v)
    return GridAxis(key, tuple(values))


def parse_sample(text: str) -> SampleRange:
    """``KEY=LO:HI`` for a numeric key."""
    if "=" not in text:
        raise ParameterError(f"--sample {text}: expected KEY=LO:HI")
    key, spec = (s.strip() for s in text.split("=", 1))
    meta = _field_meta(key)
    if _kind(meta) == "str":
        raise ParameterError(f"--sample {key}: a choice ({', '.join(meta['choices'])}) cannot be sampled; use --param")
    parts = spec.split(":")
    if len(parts) != 2:
        raise ParameterError(f"--sample {text}: expected KEY=LO:HI")
    lo, hi = (_number(key, p, w) for p, w in zip(parts, ("LO", "HI")))
    if not lo < hi:
        raise ParameterError(f"--sample {text}: LO {lo:g} must be below HI {hi:g}")
    return SampleRange(key, lo, hi)


def sample_points(ranges: Sequence[SampleRange], n: int, seed: int, design: str) -> list[tuple]:
    """``n`` points of a Latin hypercube or a scrambled Sobol sequence (scipy.stats.qmc), scaled."""
    if design not in DESIGNS:
        raise ParameterError(f"--design {design!r} is not one of {', '.join(DESIGNS)}")
    from scipy.stats import qmc

    d = len(ranges)
    if design == "lhs":
        u = qmc.LatinHypercube(d=d, seed=seed).random(n)
    else:
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # scipy warns when n is not a power of two
            u = qmc.Sobol(d=d, scramble=True, seed=seed).random(n)
    points = []
    for row in u:
        pt = []
        for r, x in zip(ranges, row):
            v = r.lo + float(x) * (r.hi - r.lo)
            pt.append(int(round(v)) if _kind(_field_meta(r.key)) == "int" else v)
        points.append(tuple(pt))
    return points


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
            "pamarm_version": pamarm.__version__,
            "table_revision": TABLE_REVISION,
            "rig_sha256": hashlib.sha256(rig_to_toml(self.rig).encode()).hexdigest(),
            "keys": list(self.keys),
            "design": self.design,
            "n_cases": self.n_cases,
            "cases_sha256": hashlib.sha256(json.dumps(self.cases).encode()).hexdigest(),
            "chunk_size": self.chunk_size,
            "series": list(self.series),
            "series_every": self.series_every,
        }
        self.__dict__["_described"] = ((id(self.cases), len(self.cases), self.chunk_size, self.series, self.series_every), described)
        return dict(described)

    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.describe(), sort_keys=True).encode()).hexdigest()


def default_chunk_size(n_cases: int) -> int:
    """About 100 chunks (at least a few cases each, at most 100): small scheduling overhead, fine
    progress and little lost on a kill. Depends only on the case count."""
    return max(1, min(100, math.ceil(n_cases / 100)))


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
        raise ParameterError(f"the design has {size} cases, more than {MAX_CASES}")
    for name in series:
        if name not in S.NAMES:
            raise ParameterError(f"--series {name}: unknown signal; known: {', '.join(S.NAMES)}")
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
    return SweepSpec(rig=rig, keys=tuple(keys), cases=cases, chunk_size=chunk_size or default_chunk_size(len(cases)),
                     series=tuple(series), series_every=series_every, design=info)


# --- running one chunk (in a worker) ------------------------------------------------------------

_local = threading.local()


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


def run_case(rig: Rig, keys: Sequence[str], values: Sequence, series: Sequence[str] = (), series_every: int = 10) -> dict:
    """One case: metrics, status and message (never raises for a bad case)."""
    from pamarm.sim.engine import Status, run

    row: dict[str, Any] = {k: math.nan for k in M.METRIC_KEYS}
    row.update(status="ok", message="", steps=0)
    for name in series:
        row[f"series_{name}"] = None
    try:
        this_rig = case_rig(rig, _changes(keys, values))
        # the kernel scores the run as it goes: rows are recorded only for the series asked for
        samples = int(round(this_rig.sim.duration / this_rig.controller.sample_period)) + 1 if series else 0
        buf = getattr(_local, "buffer", None)
        if buf is None or buf.shape[0] != samples:
            buf = _local.buffer = np.empty((samples, S.N_SIGNALS))  # one buffer per worker thread: memory flat in cases
        status, rows, steps, data, metrics = run(this_rig, out=buf)
        st = Status(status)
        row["steps"] = steps
        if st is Status.OK:
            row.update(metrics)
        else:
            t = max(rows - 1, 0) * this_rig.controller.sample_period
            row.update(status=st.name.lower(), message=f"simulation stopped at t = {t:.4f} s: {st.message}")
        for name in series:
            row[f"series_{name}"] = data[:rows:series_every, S.INDEX[name]].tolist()
    except PamarmError as exc:
        row.update(status="invalid", message=str(exc))
    except Exception as exc:  # a bug must not lose the other cases; it is recorded with its type
        row.update(status="error", message=f"{type(exc).__name__}: {exc}")
    return row


def _peak_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux reports KiB


def run_chunk(task: dict) -> dict:
    """Run the cases of one chunk; returns the rows as columns plus the worker's identity and peak
    memory. ``task``: rig (as a dict), keys, cases [(index, values)], series, series_every."""
    rig = rig_from_dict(task["rig"])
    rows = [run_case(rig, task["keys"], values, task["series"], task["series_every"]) for _, values in task["cases"]]
    return {
        "chunk": task["chunk"],
        "case": [i for i, _ in task["cases"]],
        "values": [list(v) for _, v in task["cases"]],
        "rows": rows,
        "worker": f"{os.uname().nodename}:{os.getpid()}",
        "peak_rss": _peak_rss_bytes(),
    }


# --- tables -------------------------------------------------------------------------------------


def _schema(spec: SweepSpec):
    import pyarrow as pa

    types = {"float": pa.float64(), "int": pa.int64(), "str": pa.string()}
    cols = [pa.field("case", pa.int64())]
    cols += [pa.field(k, types[kind]) for k, kind in zip(spec.keys, spec.kinds())]
    cols += [pa.field("status", pa.string()), pa.field("message", pa.string()), pa.field("steps", pa.int64())]
    cols += [pa.field(k, pa.float64()) for k in M.METRIC_KEYS]
    cols += [pa.field(f"series_{n}", pa.list_(pa.float64())) for n in spec.series]
    meta = dict(spec.describe(), fingerprint=spec.fingerprint(),
                series_interval_s=spec.rig.controller.sample_period * spec.series_every if spec.series else None)
    return pa.schema(cols, metadata={SCHEMA_KEY: json.dumps(meta, sort_keys=True).encode()})


def chunk_table(spec: SweepSpec, result: dict):
    import pyarrow as pa

    schema = _schema(spec)
    data: dict[str, list] = {"case": result["case"]}
    for j, k in enumerate(spec.keys):
        data[k] = [v[j] for v in result["values"]]
    for name in schema.names:
        if name not in data:
            data[name] = [r[name] for r in result["rows"]]
    return pa.Table.from_pydict(data, schema=schema)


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


def _prepare(spec: SweepSpec, out: Path, overwrite: bool) -> tuple[Path, set[int]]:
    """Create or reopen the parts folder; returns it and the chunks already done."""
    from pamarm.io.output import atomic_write_text

    fp = spec.fingerprint()
    parts = parts_dir(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SweepError(f"--out {out}: cannot create the folder ({exc.strerror})") from None
    if out.is_dir():
        raise SweepError(f"--out {out}: is a directory, expected a .parquet file name")
    manifest = parts / "manifest.json"
    if parts.is_dir() and not overwrite:
        try:
            old = json.loads(manifest.read_text()).get("fingerprint")
        except (OSError, ValueError):
            old = None
        if old is not None and old != fp:
            raise SweepError(f"--out {out}: {parts} holds an unfinished sweep with other arguments; run that "
                             f"sweep again to finish it, or pass --overwrite to discard it")
        if old is None:  # unreadable: the part files carry the fingerprint too, rewrite the manifest
            manifest.unlink(missing_ok=True)
    if overwrite and parts.is_dir():
        shutil.rmtree(parts)
    try:
        parts.mkdir(exist_ok=True)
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
    return parts, done


def _assemble(spec: SweepSpec, out: Path, parts: Path) -> dict:
    """Stream the part files, in case order, into ``out`` (atomically); return the status counts."""
    import pyarrow.parquet as pq

    schema = _schema(spec)
    counts: dict[str, int] = {}
    with atomic_output(out) as tmp, pq.ParquetWriter(tmp, schema) as writer:
        for i in range(spec.n_chunks):
            t = pq.read_table(_chunk_path(parts, i)).replace_schema_metadata(schema.metadata)
            for s in t.column("status").to_pylist():
                counts[s] = counts.get(s, 0) + 1
            writer.write_table(t)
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


def _worker_init() -> None:
    """Ctrl-C is for the sweep process, which stops the pool and keeps the finished chunks."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _local_results(tasks: list[dict], workers: int, executor: str) -> Iterable[dict]:
    if workers <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield run_chunk(t)
        return
    import concurrent.futures as cf

    if executor == "threads":
        pool = cf.ThreadPoolExecutor(max_workers=workers)
    else:
        import multiprocessing as mp

        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init)
    from concurrent.futures.process import BrokenProcessPool

    try:
        futures = [pool.submit(run_chunk, t) for t in tasks]
        for f in cf.as_completed(futures):
            yield f.result()
    except BrokenProcessPool:
        raise SweepError("a worker process died (out of memory or killed?); the finished chunks are kept: "
                         "run the same command again to resume") from None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _dask_results(tasks: list[dict], scheduler: str, fingerprint: str) -> Iterable[dict]:
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise SweepError("--scheduler needs dask.distributed: pip install 'pamarm[distributed]'") from None
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        raise SweepError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    try:
        futures = [client.submit(run_chunk, t, key=f"pamarm-sweep-{fingerprint[:12]}-{t['chunk']}", pure=False)
                   for t in tasks]
        for f in as_completed(futures):
            try:
                res = f.result()
            except Exception as exc:  # a lost worker (KilledWorker) or a broken environment on a worker
                raise SweepError(f"--scheduler {scheduler}: a chunk failed on the cluster ({type(exc).__name__}: "
                                 f"{exc}); the finished chunks are kept: run the same command again to resume") from None
            yield res
    finally:
        client.close()


def run_sweep(spec: SweepSpec, out: str | Path, *, workers: int | None = None, executor: str = "processes",
              scheduler: str | None = None, overwrite: bool = False,
              progress: Callable[[int, int, int], Any] | None = None) -> SweepReport:
    """Run (or finish) the sweep ``spec`` into the Parquet file ``out``.

    ``workers``: local worker count (default: all usable cores); ``executor``: ``"processes"`` or
    ``"threads"`` (the kernel runs without the GIL); ``scheduler``: a Dask scheduler address such
    as ``tcp://host:8786`` (then workers/executor are the cluster's). ``progress(done, total,
    resumed)`` is called as chunks finish.
    """
    if executor not in EXECUTORS:
        raise ParameterError(f"--executor {executor!r} is not one of {', '.join(EXECUTORS)}")
    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ParameterError(f"--workers {workers}: expected at least 1")
    out = Path(out)
    fp = spec.fingerprint()
    start = time.perf_counter()
    cpu0 = _cpu_seconds()
    if out.is_file() and not overwrite:
        if read_fingerprint(out) == fp:  # finished before: nothing to do
            shutil.rmtree(parts_dir(out), ignore_errors=True)
            counts = _status_counts(out)
            if progress:
                progress(spec.n_cases, spec.n_cases, spec.n_cases)
            return SweepReport(str(out), spec.n_cases, counts.get("ok", 0), spec.n_cases - counts.get("ok", 0),
                               spec.n_cases, 0, 0.0, 0.0, _peak_rss_bytes() / 2**20, workers,
                               "dask" if scheduler else executor, spec.n_chunks, counts)
        raise SweepError(f"--out {out}: exists and holds another table; pass --overwrite to replace it")
    parts, done = _prepare(spec, out, overwrite)
    resumed = sum(len(spec.chunk(i)) for i in done)
    rig_dict = spec.rig.to_dict()
    tasks = [{"chunk": i, "rig": rig_dict, "keys": list(spec.keys), "cases": spec.chunk(i),
              "series": list(spec.series), "series_every": spec.series_every}
             for i in range(spec.n_chunks) if i not in done]
    results = _dask_results(tasks, scheduler, fp) if scheduler else _local_results(tasks, workers, executor)
    finished = resumed
    worker_peaks: dict[str, int] = {}
    if progress:
        progress(finished, spec.n_cases, resumed)
    for res in results:
        _atomic_parquet(chunk_table(spec, res), _chunk_path(parts, res["chunk"]))
        if res["worker"] != f"{os.uname().nodename}:{os.getpid()}":
            worker_peaks[res["worker"]] = max(worker_peaks.get(res["worker"], 0), res["peak_rss"])
        finished += len(res["case"])
        if progress:
            progress(finished, spec.n_cases, resumed)
    counts = _assemble(spec, out, parts)
    seconds = time.perf_counter() - start
    computed = spec.n_cases - resumed
    peak = _peak_rss_bytes() + sum(worker_peaks.values())
    return SweepReport(
        out=str(out), cases=spec.n_cases, ok=counts.get("ok", 0), failed=spec.n_cases - counts.get("ok", 0),
        resumed_cases=resumed, computed_cases=computed, seconds=seconds,
        runs_per_s=computed / seconds if seconds > 0 else 0.0, peak_mb=peak / 2**20,
        workers=len(worker_peaks) if scheduler else workers, executor="dask" if scheduler else executor,
        chunks=spec.n_chunks, status_counts=counts, cpu_s=_cpu_seconds() - cpu0,
    )
