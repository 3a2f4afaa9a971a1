"""The Python API: everything the command line does, in a few obvious lines.

```python
import pamarm
result = pamarm.simulate(theta_alpha_deg=20)            # the paper's case, the energy law
result.metrics["speed_integral_rad"], result.status
df = result.to_pandas()                                 # the CSV's columns and units
```

Each function is a thin face over the library (``pamarm.io.config``, ``pamarm.sim.engine``,
``pamarm.study``): the task options are named as on the command line, with their unit in the
name (``theta_alpha_deg``, ``target_deg``, ``stiffness_nm_per_deg``, ``load_n``, ``duration_s``),
and any rig parameter is set in SI units through ``overrides``, a mapping such as
``{"brake.coil_time_constant": 0.005}`` (a key may also carry a unit suffix:
``{"controller.dissipation_section_deg": 20}``). A ``rig`` is a `pamarm.params.Rig`, the
path of a rig file (or of a folder holding ``rig.toml``), a shipped rig's name (``"tomori2013"``,
``"festo_dmsp20"``, ``"mckibben_lab"``) or None (the paper's rig).

The first run on a machine compiles the simulation kernel (20 s to a minute, once; it is
cached): a line on stderr says so. Bad arguments raise `ValueError` (a
[`pamarm.params.ParameterError`][pamarm.params.ParameterError]) naming the
keyword argument and what is allowed; a run that fails raises
[`pamarm.sim.engine.SimulationError`][pamarm.sim.engine.SimulationError] unless ``throw=False``.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Union

from pamarm.params import PamarmError, ParameterError, Rig

if TYPE_CHECKING:  # pragma: no cover
    from pamarm.results import CompareResult, IdentifyResult, ReproduceResult, SweepResult, TuneResult
    from pamarm.sim.result import SimulationResult

__all__ = ["load_rig", "simulate", "sweep", "compare", "tune", "reproduce", "identify"]

from pamarm.units import RAD_PER_DEG
RigLike = Union[Rig, str, os.PathLike, None]
Overrides = Union[Mapping[str, Any], None]
#: A scenario set: None (the default set), a TOML file of [[scenario]] tables, or scenarios as
#: mappings (name, load_n, target_deg, stiffness_nm_per_deg) or ``pamarm.study.compare.Scenario``.
Scenarios = Union[str, os.PathLike, Sequence[Any], None]

#: The command line's options and the keyword arguments that mean the same, for the messages of
#: the library's own checks (written for the command line) when they reach a Python caller.
_FLAG_TO_ARG = {
    "--theta-alpha": "theta_alpha_deg", "--target": "target_deg", "--stiffness": "stiffness_nm_per_deg",
    "--load": "load_n", "--duration": "duration_s", "--controller": "law", "--set": "overrides", "--rig": "rig",
    "--out": "out", "--overwrite": "overwrite=True", "--allow-large": "allow_large=True", "--n": "n",
    "--seed": "seed", "--design": "design", "--workers": "workers", "--executor": "executor",
    "--scheduler": "scheduler", "--chunk-size": "chunk_size", "--series-every": "series_every",
    "--series": "series", "--param": "grid", "--sample": "sample", "--weights": "weights", "--points": "points",
    "--scenarios": "scenarios", "--experiment": "experiment", "--max-input-mb": "max_input_mb",
    "--params": "params", "--validate": "validate", "--noise": "noise", "--starts": "starts",
    "--brake-bench": "brake_bench", "--muscle-bench": "muscle_bench",
}
_FLAG = re.compile(r"(?<![\w-])--[a-z][a-z-]*")


def _pythonise(message: str, flags: Mapping[str, str] | None = None) -> str:
    table = {**_FLAG_TO_ARG, **(flags or {})}
    return _FLAG.sub(lambda m: table.get(m.group(0), m.group(0)), message)


@contextlib.contextmanager
def _python_errors(flags: Mapping[str, str] | None = None):
    """Errors of the library's checks name keyword arguments, not command-line options."""
    try:
        yield
    except PamarmError as exc:
        if exc.args and isinstance(exc.args[0], str):
            exc.args = (_pythonise(exc.args[0], flags), *exc.args[1:])
        raise


def _number(name: str, value, unit: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{name} = {value!r}: expected a number [{unit}], got {type(value).__name__}")
    if not math.isfinite(value):
        raise ParameterError(f"{name} = {value!r}: expected a finite number [{unit}]")
    return float(value)


def _integer(name: str, value, lo: int, hi: int | None = None) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise ParameterError(f"{name} = {value!r}: expected an integer >= {lo}, got {type(value).__name__}")
    if value < lo or (hi is not None and value > hi):
        raise ParameterError(f"{name} = {value}: expected an integer in [{lo}, {hi if hi is not None else 'inf'}]")
    return value


def _choice(name: str, value, choices: Sequence[str]) -> str:
    if value not in choices:
        raise ParameterError(f"{name} = {value!r}: expected one of {', '.join(map(repr, choices))}")
    return value


def _base_rig(rig: RigLike) -> Rig:
    from pamarm.io import config

    if isinstance(rig, Rig):
        return rig
    if rig is not None and not isinstance(rig, (str, os.PathLike)):
        raise ParameterError(f"rig = {rig!r}: expected a Rig, the path of a rig file or a shipped rig's name "
                             f"({', '.join(config.builtin_rigs())}), got {type(rig).__name__}")
    with _python_errors({"--rig": "rig"}):
        return config.load_rig(rig)


def _task_rig(rig: RigLike, *, law: str | None = None, theta_alpha_deg: float | None = None,
              target_deg: float | None = None, stiffness_nm_per_deg: float | None = None, load_n: float | None = None,
              duration_s: float | None = None, overrides: Overrides = None, sections: Mapping | None = None) -> Rig:
    """The rig with the overrides (SI) applied, then the task options (in their units)."""
    from pamarm import _laws
    from pamarm.io.config import overrides_from_mapping

    base = _base_rig(rig)
    changes = overrides_from_mapping(overrides, "overrides")
    for section, table in (sections or {}).items():
        from pamarm.params import SECTIONS

        if section not in SECTIONS:
            raise TypeError(f"unexpected keyword argument {section!r}: give a rig section ({', '.join(SECTIONS)}) as a "
                            f"mapping, a task option, or overrides={{...}}")
        if not isinstance(table, Mapping):
            raise ParameterError(f"{section} = {table!r}: expected a mapping of [{section}] keys to SI values")
        for k, v in overrides_from_mapping({section: dict(table)}, section).get(section, {}).items():
            changes.setdefault(section, {})[k] = v
    named = {
        ("task", "target"): (_number("target_deg", target_deg, "deg"), RAD_PER_DEG),
        ("task", "stiffness"): (_number("stiffness_nm_per_deg", stiffness_nm_per_deg, "N m/deg"), 1.0 / RAD_PER_DEG),
        ("task", "load"): (_number("load_n", load_n, "N"), 1.0),
        ("sim", "duration"): (_number("duration_s", duration_s, "s"), 1.0),
        ("controller", "dissipation_section"): (_number("theta_alpha_deg", theta_alpha_deg, "deg"), RAD_PER_DEG),
    }
    if theta_alpha_deg is not None and theta_alpha_deg <= 0:
        raise ParameterError(f"theta_alpha_deg = {theta_alpha_deg:g}: the dissipation section must be in "
                             f"(0, theta_d] deg")
    for (section, key), (value, scale) in named.items():
        if value is not None:
            changes.setdefault(section, {})[key] = value * scale
    if law is not None:
        _laws.check_law(law, "law =")
        changes.setdefault("controller", {})["law"] = law
    with _python_errors({"--set": "overrides"}):
        out = base.replace(**changes) if changes else base
    if theta_alpha_deg is not None:
        _laws.check_section_option(out.controller.law, out, f"theta_alpha_deg = {theta_alpha_deg:g}")
    return out


def load_rig(path: str | os.PathLike | None = None, *, overrides: Overrides = None, law: str | None = None,
             theta_alpha_deg: float | None = None, target_deg: float | None = None,
             stiffness_nm_per_deg: float | None = None, load_n: float | None = None, duration_s: float | None = None,
             **sections: Mapping[str, Any]) -> Rig:
    """Load a rig, strictly, with changes.

    ``path``: a rig file, a folder holding ``rig.toml``, a shipped rig's name, or None (the
    paper's rig, ``tomori2013``). ``overrides``: SI values by key (``{"sim.dt": 5e-5}``); a rig
    section may also be given as a keyword argument (``brake={"coil_time_constant": 0.005}``).
    The task options (``law``, ``theta_alpha_deg``, ``target_deg``, ``stiffness_nm_per_deg``,
    ``load_n``, ``duration_s``) are applied last, as on the command line.

    ```python
    rig = pamarm.load_rig("festo_dmsp20", load_n=20, overrides={"brake.coil_time_constant": 0.01})
    ```
    """
    if path is not None and not isinstance(path, (str, os.PathLike)):
        raise ParameterError(f"path = {path!r}: expected the path of a rig file or a shipped rig's name")
    return _task_rig(path, law=law, theta_alpha_deg=theta_alpha_deg, target_deg=target_deg,
                     stiffness_nm_per_deg=stiffness_nm_per_deg, load_n=load_n, duration_s=duration_s,
                     overrides=overrides, sections=sections)


def simulate(rig: RigLike = None, *, law: str | None = None, theta_alpha_deg: float | None = None,
             target_deg: float | None = None, stiffness_nm_per_deg: float | None = None, load_n: float | None = None,
             duration_s: float | None = None, overrides: Overrides = None, throw: bool = True,
             allow_large: bool = False, inputs: str | os.PathLike | None = None) -> "SimulationResult":
    """Simulate the rig's step task; as ``pamarm simulate``.

    ``inputs``: a log to replay (``pamarm simulate --inputs``; docs/identify.md): a ``pamarm run
    --out`` or ``pamarm simulate --out`` folder, or a CSV with ``time_s``, ``theta_deg`` and the
    three command columns. The plant is then driven by the recorded commands, held over each
    sample, instead of the controllers (``law`` plays no part; the log's length sets the
    duration); without ``rig``, a folder's ``config.toml`` is the rig. The result's ``law`` is
    ``"replay"`` and its time the log's.

    Returns a [`SimulationResult`][pamarm.sim.result.SimulationResult]: ``result["theta"]`` (SI signals by
    name), ``result.metrics`` (the ``--json`` keys), ``result.status``, ``.to_pandas()``
    (the columns and units of ``timeseries.csv``) and ``.plot()``. A run that stops on a
    non-finite state or a violated bound raises [`SimulationError`][pamarm.sim.engine.SimulationError]
    (its ``.result`` holds what was computed) unless ``throw=False``. A run above the cost limits
    (``docs/files_and_limits.md``) needs ``allow_large=True``.

    ```python
    r = pamarm.simulate(law="skyhook", overrides={"controller.skyhook_damping": 0.4})
    ```
    """
    from pamarm import cost
    from pamarm.sim.engine import simulate as _simulate

    from pamarm._progress import prepare_kernel

    if inputs is not None:
        return _replay(rig, inputs, throw=throw, allow_large=allow_large, law=law, theta_alpha_deg=theta_alpha_deg,
                       target_deg=target_deg, stiffness_nm_per_deg=stiffness_nm_per_deg, load_n=load_n,
                       duration_s=duration_s, overrides=overrides)
    r = _task_rig(rig, law=law, theta_alpha_deg=theta_alpha_deg, target_deg=target_deg,
                  stiffness_nm_per_deg=stiffness_nm_per_deg, load_n=load_n, duration_s=duration_s, overrides=overrides)
    with _python_errors():
        cost.check_rig(r, allow_large=allow_large)
        prepare_kernel(r)  # the first run on a machine compiles the kernel: said on stderr, once
        return _simulate(r, throw=throw)


def _replay(rig: RigLike, inputs, *, throw: bool, allow_large: bool, duration_s, **task) -> "SimulationResult":
    """``simulate(inputs=LOG)``: the log's commands replayed on the rig (its own config.toml by default)."""
    from pamarm import cost
    from pamarm._progress import prepare_kernel
    from pamarm.io.logs import find_log_file, load_log, replay_log

    if not isinstance(inputs, (str, os.PathLike)):
        raise ParameterError(f"inputs = {inputs!r}: expected the path of a log folder or CSV file")
    if duration_s is not None:
        raise ParameterError("duration_s: a replay lasts as long as its log (inputs = ...); leave duration_s out")
    with _python_errors():
        _, config = find_log_file(inputs)
    if rig is not None and config is not None:  # the rig's physics with the log's experiment (its task)
        from pamarm.io.config import load_rig as _load

        with _python_errors():
            rig = _base_rig(rig).replace(task=_load(config).task.to_dict())
    r = _task_rig(config if rig is None and config is not None else rig, **task)
    with _python_errors():
        log = load_log(inputs, r)
        period = r.controller.sample_period
        r = r.replace(sim={"duration": max(int(log.index[-1]), 1) * period})
        cost.check_rig(r, allow_large=allow_large)
        prepare_kernel(r)
        return replay_log(r, log, throw=throw)


def _axis_text(name: str, values) -> str:
    """A grid axis as the text of ``--param`` (exact: floats by repr), for one parser of both."""
    if isinstance(values, str):
        return f"{name}={values}"
    try:
        items = list(values)
    except TypeError:
        raise ParameterError(f"grid[{name!r}] = {values!r}: expected a sequence of values or a "
                             f"'START:STOP:STEP' string") from None
    if not items:
        raise ParameterError(f"grid[{name!r}]: no values")
    text = []
    for v in items:
        if hasattr(v, "item"):
            v = v.item()  # numpy scalars
        if isinstance(v, bool) or not isinstance(v, (int, float, str)):
            raise ParameterError(f"grid[{name!r}]: {v!r} is not a number or a choice")
        if isinstance(v, str) and ("," in v or not v.strip()):
            raise ParameterError(f"grid[{name!r}]: {v!r} is not a valid value")
        text.append(repr(v) if isinstance(v, float) else str(v))
    return f"{name}={','.join(text)}"


def sweep(rig: RigLike = None, *, grid: Mapping[str, Any] | None = None,
          sample: Mapping[str, tuple[float, float]] | None = None, n: int | None = None, seed: int = 0,
          design: str = "lhs", law: str | None = None, theta_alpha_deg: float | None = None,
          target_deg: float | None = None, stiffness_nm_per_deg: float | None = None, load_n: float | None = None,
          duration_s: float | None = None, overrides: Overrides = None, out: str | os.PathLike | None = None,
          overwrite: bool = False, workers: int | None = None, executor: str = "processes",
          scheduler: str | None = None, chunk_size: int | None = None, series: Sequence[str] = (),
          series_every: int = 10, allow_large: bool = False, progress: bool = False) -> "SweepResult":
    """A grid and/or random study of any rig keys; as ``pamarm sweep``.

    ``grid``: key -> values (a sequence, or a ``"START:STOP:STEP"`` string, STOP included); the
    grid is the product of the axes. ``sample``: key -> (lo, hi), drawn ``n`` times by
    ``design`` (``"lhs"`` or ``"sobol"``) with ``seed``. A key is a rig key in SI
    (``"task.load"``), a key with a unit suffix (``"controller.dissipation_section_deg"``) or a
    task option (``"theta_alpha_deg"``); its column in the table carries the unit
    (``theta_alpha_deg``, ``task.load_n``). The other options set the base rig.

    The cases run on ``workers`` local processes (or threads), or on a Dask ``scheduler``.
    Returns a [`SweepResult`][pamarm.results.SweepResult] (``.to_pandas()``, ``.plot()``); with ``out``
    (a folder) the table is also kept as ``out/sweep.parquet``, and an interrupted sweep resumes
    when called again with the same arguments. A sweep in which every case is invalid raises
    [`ParameterError`][pamarm.params.ParameterError] (its ``.result`` holds the table).

    ```python
    table = pamarm.sweep(grid={"theta_alpha_deg": [10, 20, 30]}, duration_s=2).to_pandas()
    ```
    """
    from pamarm.results import SweepResult
    from pamarm.study import sweep as W

    base = _task_rig(rig, law=law, theta_alpha_deg=theta_alpha_deg, target_deg=target_deg,
                     stiffness_nm_per_deg=stiffness_nm_per_deg, load_n=load_n, duration_s=duration_s,
                     overrides=overrides)
    for name, mapping in (("grid", grid), ("sample", sample)):
        if mapping is not None and not isinstance(mapping, Mapping):
            raise ParameterError(f"{name} = {mapping!r}: expected a mapping of rig keys to values")
    _integer("n", n, 1, W.MAX_CASES)
    _integer("seed", seed, 0, W.MAX_SEED)
    _integer("workers", workers, 1)
    _integer("chunk_size", chunk_size, 1, W.MAX_CASES)
    _integer("series_every", series_every, 1)
    _choice("design", design, W.DESIGNS)
    _choice("executor", executor, W.EXECUTORS)
    if isinstance(series, str):
        series = [series]
    if sample and n is None:
        raise ParameterError("sample is given but n, the number of sampled cases, is not")
    if n is not None and not sample:
        raise ParameterError(f"n = {n} is given but there is no sample={{key: (lo, hi)}} to draw")
    if not grid and not sample:
        raise ParameterError("nothing to sweep: give grid={key: values} and/or sample={key: (lo, hi)} with n")
    flags = {"--param": "grid", "--sample": "sample"}
    with _python_errors(flags):
        axes = [W.parse_param(_axis_text(k, v)) for k, v in (grid or {}).items()]
        ranges = []
        for k, v in (sample or {}).items():
            try:
                lo, hi = v
            except (TypeError, ValueError):
                raise ParameterError(f"sample[{k!r}] = {v!r}: expected (lo, hi)") from None
            lo, hi = _number(f"sample[{k!r}][0]", lo, "the key's unit"), _number(f"sample[{k!r}][1]", hi,
                                                                                   "the key's unit")
            ranges.append(W.parse_sample(f"{k}={lo!r}:{hi!r}"))
        if scheduler is not None:
            W.check_scheduler(scheduler)
        spec = W.build_spec(base, axes, ranges, n=n, seed=seed, design=design, chunk_size=chunk_size,
                            series=list(series), series_every=series_every)
        bar = _bar("sweep", progress)
        from pamarm._progress import prepare_kernel

        if scheduler is None:
            prepare_kernel(base, batch=True)
        with tempfile.TemporaryDirectory(prefix="pamarm-sweep-") if out is None else contextlib.nullcontext() as tmp:
            folder = Path(tmp) if out is None else _out_folder(out)
            table_path = folder / "sweep.parquet"
            try:
                report = W.run_sweep(spec, table_path, workers=workers, executor=executor, scheduler=scheduler,
                                     overwrite=overwrite, allow_large=allow_large, progress=bar)
            finally:
                if bar is not None:
                    bar.close()
            import pyarrow.parquet as pq

            table = pq.read_table(table_path)
    result = SweepResult(table, report, None if out is None else table_path)
    _refuse_all_invalid(result)
    return result


def _refuse_all_invalid(result) -> None:
    counts = result.status_counts
    if result.cases and counts.get("invalid", 0) == result.cases:
        first = result.table.column("message")[0].as_py()
        exc = ParameterError(f"every case of the sweep is invalid ({result.cases} cases); the first: {first}")
        exc.result = result
        raise exc


def _out_folder(out) -> Path:
    if not isinstance(out, (str, os.PathLike)):
        raise ParameterError(f"out = {out!r}: expected the path of a folder")
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise ParameterError(f"out = {str(p)!r}: exists and is not a folder (out is the folder the files go into)")
    return p


def _bar(desc: str, progress: bool):
    if not progress:
        return None
    from pamarm._progress import Progress

    return Progress(desc, notebook=True, prefix="")


def _scenarios(scenarios: Scenarios) -> list | None:
    """None (the default set), a scenario file's path, or a list of Scenario or mappings with
    name, load_n, target_deg and stiffness_nm_per_deg."""
    from pamarm.study import scenarios as S

    if scenarios is None:
        return None
    if isinstance(scenarios, (str, os.PathLike)):
        with _python_errors({"--scenarios": "scenarios"}):
            return S.load_scenarios(scenarios)
    out = []
    for i, s in enumerate(scenarios):
        if isinstance(s, S.Scenario):
            out.append(s)
            continue
        if not isinstance(s, Mapping):
            raise ParameterError(f"scenarios[{i}] = {s!r}: expected a mapping with name, load_n, target_deg, "
                                 f"stiffness_nm_per_deg (or a Scenario)")
        keys = {"name", "load_n", "target_deg", "stiffness_nm_per_deg"}
        if set(s) != keys:
            raise ParameterError(f"scenarios[{i}]: expected exactly the keys {', '.join(sorted(keys))}, got "
                                 f"{', '.join(sorted(map(str, s)))}")
        vals = {k: _number(f"scenarios[{i}][{k!r}]", s[k], "") for k in keys - {"name"}}
        out.append(S.Scenario(str(s["name"]), vals["load_n"], vals["target_deg"] * RAD_PER_DEG,
                              vals["stiffness_nm_per_deg"] / RAD_PER_DEG))
    if not out:
        raise ParameterError("scenarios: expected at least one scenario")
    return out


def compare(rig: RigLike = None, *, laws: Sequence[str] | None = None, scenarios: Scenarios = None, sweep: bool = True,
            target_deg: float | None = None, stiffness_nm_per_deg: float | None = None, load_n: float | None = None,
            duration_s: float | None = None, overrides: Overrides = None, out: str | os.PathLike | None = None,
            overwrite: bool = False, plot: bool = True, workers: int | None = None, executor: str = "processes",
            allow_large: bool = False, progress: bool = False) -> "CompareResult":
    """Every brake law over a scenario set, each metric divided by the brake-off run of the same
    scenario; as ``pamarm compare``.

    ``laws``: the laws to run (default: all; the paper's is always run). ``scenarios``: None (the
    paper's case plus loads 0-15 N x targets 30-90 deg x stiffness 0.05-0.2 N m/deg), a TOML file
    of ``[[scenario]]`` tables, or a list of mappings with ``name``, ``load_n``, ``target_deg``,
    ``stiffness_nm_per_deg``. ``sweep=False`` runs each law at the rig's setting only. With
    ``out`` (a folder) the files of ``pamarm compare --out`` are written too.

    Returns a [`CompareResult`][pamarm.results.CompareResult] (``.to_pandas()``: every run; ``.summary()``,
    ``.best()``, ``.findings``, ``.plot()``: the Pareto figure).
    """
    from pamarm import _laws, cost
    from pamarm.results import CompareResult
    from pamarm.study import compare as C

    r = _task_rig(rig, target_deg=target_deg, stiffness_nm_per_deg=stiffness_nm_per_deg, load_n=load_n,
                  duration_s=duration_s, overrides=overrides)
    if laws is not None:
        if isinstance(laws, str):
            laws = [laws]
        laws = [_laws.check_law(law, "laws: ") for law in laws]
        if not laws:
            raise ParameterError(f"laws = []: name at least one brake law; known: {', '.join(_laws.law_names())}")
    _integer("workers", workers, 1)
    _choice("executor", executor, ("processes", "threads"))
    sc = _scenarios(scenarios)
    with _python_errors():
        cost.check_rig(r, allow_large=allow_large, what="each run of the comparison")
    with _python_errors(), _folder(out, overwrite, "compare") as folder:
        from pamarm._progress import prepare_kernel

        prepare_kernel(r)
        bar = _bar("compare", progress)
        try:
            result = C.compare(r, sc, laws, sweep=sweep, progress=bar, workers=workers, executor=executor)
        finally:
            if bar is not None:
                bar.close()
        if folder is not None:
            from pamarm.study.writers import comparison_document, write_comparison

            write_comparison(folder, r, result, comparison_document(r, result, None), plot=plot)
    return CompareResult(result, r)


@contextlib.contextmanager
def _folder(out, overwrite: bool, what: str):
    """The staged output folder of a study (None without ``out``)."""
    if out is None:
        yield None
        return
    from pamarm._files import OutputFolder
    from pamarm.study.writers import COMPARE_FILES, TUNE_FILES

    files = {"compare": COMPARE_FILES, "tune": TUNE_FILES}[what]
    p = _out_folder(out)
    with OutputFolder(p, files, label=f"out = {str(p)!r}", overwrite=overwrite,
                      overwrite_label="overwrite=True") as folder:
        yield folder


def tune(rig: RigLike = None, *, law: str = "energy", param: str | None = None,
         bounds: tuple[float, float] | None = None, scenarios: Scenarios = None, paper: bool = False,
         weights: tuple[float, float, float] = (1.0, 1.0, 0.0), points: int = 17, target_deg: float | None = None,
         stiffness_nm_per_deg: float | None = None, load_n: float | None = None, duration_s: float | None = None,
         overrides: Overrides = None, out: str | os.PathLike | None = None, overwrite: bool = False,
         plot: bool = True, workers: int | None = None, executor: str = "processes", allow_large: bool = False,
         progress: bool = False) -> "TuneResult":
    """Tune a brake law's free parameter over a scenario set; as ``pamarm tune``.

    ``param``: the key to tune (default: the law's first free parameter), as a rig key
    (``"controller.dissipation_section"``) or with a unit (``"theta_alpha_deg"``); ``bounds``:
    (lower, upper) in that name's unit (default: the parameter's documented range). The
    objective is ``weights[0] J_v/off + weights[1] J_e/off + weights[2] t_s/off`` averaged over
    the scenarios (as for `compare`; ``paper=True``: the rig's own case only), searched on a
    grid of ``points`` and refined by bounded Brent search.

    Returns a [`TuneResult`][pamarm.results.TuneResult] (``.optimum`` in the parameter's display unit,
    ``.to_pandas()``: the landscape, ``.plot()``).
    """
    from pamarm import _laws, cost
    from pamarm.results import TuneResult
    from pamarm.study import tune as T
    from pamarm.study.scenarios import default_scenarios

    r = _task_rig(rig, target_deg=target_deg, stiffness_nm_per_deg=stiffness_nm_per_deg, load_n=load_n,
                  duration_s=duration_s, overrides=overrides)
    _laws.check_law(law, "law =")
    if not _laws.free_parameters(law):
        tunable = [k for k in _laws.law_names() if _laws.free_parameters(k)]
        raise ParameterError(f"law = {law!r}: no free parameter to tune; tunable laws: {', '.join(tunable)}")
    if paper and scenarios is not None:
        raise ParameterError("paper=True and scenarios exclude each other")
    _integer("points", points, 3, 10_000)
    _integer("workers", workers, 1)
    _choice("executor", executor, ("processes", "threads"))
    try:
        w = tuple(float(x) for x in weights)
    except (TypeError, ValueError):
        raise ParameterError(f"weights = {weights!r}: expected three numbers (J_v, J_e, settling)") from None
    if len(w) != 3 or any(not math.isfinite(x) or x < 0 for x in w) or sum(w) <= 0:
        raise ParameterError(f"weights = {weights!r}: expected three non-negative numbers (J_v, J_e, settling) with a "
                             f"positive sum")
    key, lower, upper = tune_parameter(law, param, bounds, "param", "bounds")
    sc = default_scenarios(r)[:1] if paper else _scenarios(scenarios)
    with _python_errors():
        cost.check_rig(r, allow_large=allow_large, what="each run of the tuning")
    with _python_errors({"--param": "param"}), _folder(out, overwrite, "tune") as folder:
        from pamarm._progress import prepare_kernel

        prepare_kernel(r)
        bar = _bar("tune", progress)
        try:
            result = T.tune(r, sc, law, key, weights=w, points=points, lower=lower, upper=upper, progress=bar,
                            workers=workers, executor=executor)
        finally:
            if bar is not None:
                bar.close()
        if folder is not None:
            from pamarm.study.writers import tune_document, write_tuning

            write_tuning(folder, result, tune_document(result, None), plot=plot)
    return TuneResult(result)


def tune_parameter(law: str, param: str | None, bounds, param_label: str, bounds_label: str):
    """(controller key, lower, upper in SI) of ``tune``'s parameter: ``param`` named as a rig key
    (``controller.X``, optionally with a unit suffix) or a task option (``theta_alpha_deg``),
    ``bounds`` in that name's unit. Shared by the command line and the API."""
    from pamarm import _laws
    from pamarm._keys import resolve

    fps = _laws.free_parameters(law)
    allowed = ", ".join(f"controller.{p.key}" for p in fps)
    if param is None:
        key, scale = fps[0].key, None
    else:
        typed = resolve(param, f"{param_label} {param}")
        section, key = typed.key.split(".", 1)
        if section != "controller" or key not in {p.key for p in fps}:
            raise ParameterError(f"{param_label} {param}: not a free parameter of the {law} law; allowed: {allowed}")
        scale = typed.scale
    if bounds is None:
        return key, None, None
    try:
        lo, hi = bounds
    except (TypeError, ValueError):
        raise ParameterError(f"{bounds_label} = {bounds!r}: expected (lower, upper)") from None
    lo = _number(f"{bounds_label}[0]", lo, "the parameter's unit")
    hi = _number(f"{bounds_label}[1]", hi, "the parameter's unit")
    if scale is None:  # the parameter's display unit (deg for angles)
        fp = next(p for p in fps if p.key == key)
        scale = 1.0 / fp.scale
    else:
        from pamarm._keys import check_plausible

        check_plausible(typed, [lo, hi], f"{bounds_label}")
    return key, lo * scale, hi * scale


def reproduce(rig: RigLike = None, *, out: str | os.PathLike | None = None, overwrite: bool = False,
              weights: tuple[float, float] = (0.75, 0.25), experiment: str | os.PathLike | None = None,
              sensitivity: bool = True, target_deg: float | None = None, stiffness_nm_per_deg: float | None = None,
              load_n: float | None = None, duration_s: float | None = None, overrides: Overrides = None,
              allow_large: bool = False, progress: bool = False) -> "ReproduceResult":
    """The paper's study: the theta_alpha sweep (0-50 deg, 1 deg steps; 0 = no brake), the
    selection, the paper's claims with verdicts, the sensitivity to the calibrated parameters;
    as ``pamarm reproduce``.

    ``weights``: (w_v, w_e) of the selection score; ``experiment``: a measured-run CSV to compare
    (Fig 10). With ``out`` (a folder) the figures, tables and report are written there; without,
    nothing is written. Returns a [`ReproduceResult`][pamarm.results.ReproduceResult] (``.selected_deg``,
    ``.claims_table()``, ``.to_pandas()``: the sweep, ``.plot()``: Fig 9).
    """
    from pamarm import cost
    from pamarm.io.measured import load_measured_run
    from pamarm.results import ReproduceResult
    from pamarm.study.reproduce import reproduce as _reproduce
    from pamarm.study.selection import Weights

    r = _task_rig(rig, target_deg=target_deg, stiffness_nm_per_deg=stiffness_nm_per_deg, load_n=load_n,
                  duration_s=duration_s, overrides=overrides)
    try:
        wv, we = (float(x) for x in weights)
    except (TypeError, ValueError):
        raise ParameterError(f"weights = {weights!r}: expected two numbers (w_v, w_e)") from None
    with _python_errors({"--weights": "weights"}):
        w = Weights(wv, we)
        cost.check_rig(r, allow_large=allow_large, at_once=6, what="each run of the study")
        measured = load_measured_run(experiment) if experiment is not None else None
    bar = _bar("reproduce", progress)
    with _python_errors(), tempfile.TemporaryDirectory(prefix="pamarm-reproduce-") if out is None \
            else contextlib.nullcontext() as tmp:
        folder = Path(tmp) if out is None else _out_folder(out)
        try:
            raw = _reproduce(r, folder, weights=w, measured=measured, sensitivity=sensitivity,
                             rig_source="Python API", command=None, progress=bar.message if bar else None,
                             overwrite=overwrite or out is None, label=f"out = {str(folder)!r}",
                             overwrite_label="overwrite=True")
        finally:
            if bar is not None:
                bar.close()
    return ReproduceResult(raw, None if out is None else folder)


def identify(logs: Sequence[str | os.PathLike] = (), *, validate: Sequence[str | os.PathLike] = (),
             params: Sequence[str] | None = None, rig: RigLike = None, noise: Mapping[str, float] | None = None,
             starts: int = 4, max_nfev: int = 60, seed: int = 0, workers: int | None = None, stage: bool = True,
             brake_bench: str | os.PathLike | None = None, muscle_bench: str | os.PathLike | None = None,
             out: str | os.PathLike | None = None, overwrite: bool = False, plot: bool = True,
             progress: bool = False) -> "IdentifyResult":
    """Fit rig parameters to logs of the rig; as ``pamarm identify`` (docs/identify.md).

    ``logs``: ``pamarm run --out`` or ``pamarm simulate --out`` folders, or CSV files (then ``rig``
    gives their task and the starting values); they are fitted together with shared parameters.
    ``validate``: logs only predicted. ``params``: rig keys to fit (default: the sonic conductance,
    the valve's lag and dead time, the joint damping, the coil's lag). ``noise``: a channel's noise
    level instead of the estimate (``{"angle_deg": 0.01, "pressure_kpa": 0.5, "force_n": 0.3}``).
    ``brake_bench``, ``muscle_bench``: bench CSVs for the static sub-fits. With ``out`` the files of
    ``pamarm identify --out`` are written there.

    Returns an [`IdentifyResult`][pamarm.results.IdentifyResult]: ``.estimates``, ``.rig`` (the
    fitted rig, for `simulate`, `compare`, `tune`), ``.not_identifiable``, ``.fit``,
    ``.validation``, ``.to_pandas()``, ``.plot()``.

    ```python
    fit = pamarm.identify(["logs/step1", "logs/step2"], validate=["logs/step3"], rig="tomori2013")
    pamarm.simulate(fit.rig)
    ```
    """
    from pamarm.results import IdentifyResult
    from pamarm.study.identify import identify as _identify
    from pamarm.study.identify import parse_noise, prepare

    for name, paths in (("logs", logs), ("validate", validate)):
        if isinstance(paths, (str, os.PathLike)):
            raise ParameterError(f"{name} = {paths!r}: expected a list of log folders or files")
    logs, validate = list(logs), list(validate)
    if isinstance(params, str):
        params = [k.strip() for k in params.split(",")]
    _integer("starts", starts, 1, 1000)
    _integer("max_nfev", max_nfev, 2, 100_000)
    _integer("seed", seed, 0, 2**32 - 1)
    _integer("workers", workers, 1)
    if noise is not None and not isinstance(noise, Mapping):
        raise ParameterError(f"noise = {noise!r}: expected a mapping such as {{'angle_deg': 0.01}}")
    if not logs and brake_bench is None and muscle_bench is None:
        raise ParameterError("logs = []: name at least one log to fit (or brake_bench=..., muscle_bench=...)")
    if validate and not logs:
        raise ParameterError("validate: the logs to predict need logs to fit")
    base = _base_rig(rig) if rig is not None else None
    flags = {"--params": "params", "--rig": "rig", "--noise": "noise"}
    with _python_errors(flags):
        levels = parse_noise(dict(noise) if noise else None, "noise:")
        raw, sources = None, {}
        if logs:
            cases, val, fitted, base = prepare(logs, validate, params, base, levels, label="params:",
                                               rig_label="rig=")
            sources = {c.name: c.log.source for c in cases + val}
            from pamarm._progress import prepare_kernel

            prepare_kernel(base)
            bar = _bar("identify", progress)
            try:
                raw = _identify(cases, fitted, val, base=base, starts=starts, seed=seed, max_nfev=max_nfev,
                                workers=workers, stage=stage, progress=bar.message if bar else None)
            finally:
                if bar is not None:
                    bar.close()
        from pamarm._files import CSV_FILE_LIMIT
        from pamarm.study import bench_fit

        start_rig = raw.rig if raw is not None else (base or _base_rig(None))
        bench = []
        if brake_bench is not None:
            bench.append(bench_fit.fit_brake_bench(brake_bench, start_rig, limit=CSV_FILE_LIMIT))
        if muscle_bench is not None:
            bench.append(bench_fit.fit_muscle_bench(muscle_bench, start_rig, limit=CSV_FILE_LIMIT))
        folder_path = None
        if out is not None:
            from pamarm._files import OutputFolder
            from pamarm.study.identify_report import BENCH_FILES, IDENTIFY_FILES, write_identify

            folder_path = _out_folder(out)
            with OutputFolder(folder_path, IDENTIFY_FILES + BENCH_FILES, label=f"out = {str(folder_path)!r}",
                              overwrite=overwrite, overwrite_label="overwrite=True") as folder:
                write_identify(folder, raw, command=None, sources=sources, plot=plot, bench=bench,
                               fitted=[c.name for c in raw.cases] if raw is not None else [])
    return IdentifyResult(raw, bench, folder_path)
