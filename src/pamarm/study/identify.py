"""Identification: the rig's parameters fitted to its logs by output error (docs/identify.md).

Every log is replayed (:mod:`pamarm.sim.replay`: the recorded commands through the plant's tick)
with the parameters being fitted shared by all logs, and each measured channel (angle, the two
pressures, the two forces) is compared with the replay sample by sample, weighted by its noise
level: the residual vector is ``(simulated - measured) / sigma`` over every channel of every log.
It is minimised by bounded ``scipy.optimize.least_squares`` (trust-region reflective) in log space
for parameters whose bounds span decades, from several starts, in two stages when the logs hold
pressures (the pneumatic keys on the pressures first, then every key on every channel). The
Jacobian is a forward difference whose columns are replays run in parallel threads (the compiled
kernel releases the GIL).

The valve dead time acts in whole control samples (the dead-time ring of :mod:`pamarm.sim.tick`):
it is not a smooth parameter, so it is fitted by a profile over whole samples: the other keys are
fitted at each dead time tried, the best is kept, and its 95 % interval is the set of dead times
whose cost lies within the chi-square threshold (3.84) of the best.

Intervals come from the Jacobian at the optimum (the residuals are noise-scaled, so (JᵀJ)⁻¹ is
the covariance, inflated by the reduced chi-square when that is above one); a parameter whose 95 %
interval is wider than ±25 % of its value, that is more than 0.95 correlated with another, or that
the outputs do not depend on is marked not identifiable, with the reason.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time as _time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from pamarm.params import SECTIONS, ParameterError, Rig
from pamarm.study.designs import latin_hypercube

DEFAULT_KEYS = ("pneumatics.sonic_conductance", "pneumatics.valve_time_constant", "pneumatics.valve_dead_time",
                "arm.joint_damping", "brake.coil_time_constant")
DEAD_TIME = "pneumatics.valve_dead_time"
#: the channels compared (signal names) and their display unit and factor from SI
CHANNELS = {"theta": ("deg", 180.0 / math.pi), "p_flexor": ("kPa", 1e-3), "p_extensor": ("kPa", 1e-3),
            "f_flexor": ("N", 1.0), "f_extensor": ("N", 1.0)}
PRESSURES = ("p_flexor", "p_extensor")
FORCES = ("f_flexor", "f_extensor")
#: a parameter is fitted in log space when its bounds are positive and span this factor or more
LOG_SPAN = 100.0
#: identifiability limits: the 95 % interval's half-width over the value, and the correlation
MAX_RELATIVE_HALF_WIDTH = 0.25
MAX_CORRELATION = 0.95
#: chi-square (1 degree of freedom) at 95 %: the dead-time profile's threshold on sum(r^2)
CHI2_95 = 3.841458820694124
#: above this reduced chi-square the fit's message says that the model misses what the logs show
MAX_REDUCED_CHI2 = 4.0
#: the multi-start scans this many points a fitted key before its local fits
SCAN_PER_KEY = 12
#: a log needs at least this many samples to be fitted
MIN_FIT_SAMPLES = 50
#: the smallest noise level a channel is given (SI): a noise-free log must not weigh infinitely
NOISE_FLOOR = {"theta": 1e-6, "p_flexor": 1.0, "p_extensor": 1.0, "f_flexor": 1e-3, "f_extensor": 1e-3}
#: relative step of the forward-difference Jacobian (in the fitted variable)
JACOBIAN_STEP = 1e-4


class IdentifyError(ParameterError):
    """A fit cannot be set up (a key that is not a numeric rig key, a log too short, ...)."""


@dataclass(frozen=True)
class Parameter:
    """One fitted key: its bounds (SI), whether it is fitted in log space, its starting value."""

    key: str
    unit: str
    lower: float
    upper: float
    log: bool
    initial: float
    doc: str = ""

    @property
    def section(self) -> str:
        return self.key.split(".", 1)[0]

    @property
    def name(self) -> str:
        return self.key.split(".", 1)[1]

    @property
    def scale(self) -> float:
        """The linear variable's unit: the starting value, else a hundredth of the range."""
        return abs(self.initial) if self.initial != 0.0 else 0.01 * (self.upper - self.lower)

    def to_z(self, value: float) -> float:
        return math.log(value) if self.log else value / self.scale

    def from_z(self, z: float) -> float:
        return math.exp(z) if self.log else float(z) * self.scale

    @property
    def z_bounds(self) -> tuple[float, float]:
        return self.to_z(self.lower), self.to_z(self.upper)


def parameter(key: str, rig: Rig, label: str = "--params") -> Parameter:
    """The :class:`Parameter` of rig key ``key`` (``section.name``), its starting value from
    ``rig``; an unknown key or one that is not a real number is an :class:`IdentifyError`."""
    section, _, name = key.partition(".")
    cls = SECTIONS.get(section)
    fields = {f.name: f for f in dataclasses.fields(cls)} if cls else {}
    if cls is None or name not in fields:
        known = ", ".join(SECTIONS)
        raise IdentifyError(f"{label} {key}: not a rig key (expected section.key with a section of {known}; "
                            f"`pamarm params` lists every key)")
    meta = fields[name].metadata
    value = getattr(getattr(rig, section), name)
    if "choices" in meta or meta.get("table") or meta.get("integer") or not isinstance(value, float):
        what = "a choice" if "choices" in meta else "a table" if meta.get("table") else \
            "an integer" if meta.get("integer") else "not used by this rig's model"
        raise IdentifyError(f"{label} {key}: is {what}, not a real number that can be fitted")
    lo, hi = (float(b) for b in meta["bounds"])
    if meta.get("open_lo"):
        lo = lo if lo > 0 else min(hi * 1e-9, max(abs(value) * 1e-6, 1e-300))
    use_log = lo > 0 and hi / lo >= LOG_SPAN
    if key == DEAD_TIME:
        use_log = False
    if use_log and value <= 0:
        value = math.sqrt(lo * hi)
    return Parameter(key, meta["unit"], lo, hi, use_log, float(value), meta.get("doc", ""))


def with_values(rig: Rig, values: dict[str, float]) -> Rig:
    """``rig`` with the keys of ``values`` (SI) set."""
    changes: dict[str, dict] = {}
    for key, v in values.items():
        section, name = key.split(".", 1)
        changes.setdefault(section, {})[name] = float(v)
    return rig.replace(**changes)


# ------------------------------------------------------------------------------------------------
# noise levels


def estimate_noise(values: np.ndarray, time: np.ndarray, floor: float) -> tuple[float, str]:
    """(standard deviation, how it was found) of a channel's noise: the spread of the samples
    before the step when there are at least 50 of them (the rig at rest), else from the second
    differences of the last third of the log (which cancel a slowly moving signal):
    sigma = rms(d2)/sqrt(6); never below ``floor``."""
    pre = values[time < 0.0]
    if pre.size >= 50:
        sigma, how = float(np.std(pre - np.polyval(np.polyfit(time[time < 0.0], pre, 1), time[time < 0.0]))), \
            "pre-step samples"
    else:
        tail = values[len(values) * 2 // 3:]
        d2 = np.diff(tail, 2)
        sigma, how = (float(np.sqrt(np.mean(d2 ** 2) / 6.0)) if d2.size else 0.0), "second differences of the last third"
    if not sigma > floor:
        return floor, f"floor ({how} give {sigma:.3g})"
    return sigma, how


# ------------------------------------------------------------------------------------------------
# the problem


@dataclass
class LogCase:
    """A log in the fit: its rig (task and every parameter not fitted), the channels compared and
    their noise levels, and the samples compared."""

    log: object  # pamarm.io.logs.ReplayLog
    rig: Rig
    channels: tuple[str, ...]
    sigma: dict[str, float]
    sigma_source: dict[str, str]

    @property
    def name(self) -> str:
        return self.log.name


def make_case(log, rig: Rig, noise: dict[str, float] | None = None, channels: Sequence[str] | None = None) -> LogCase:
    """The :class:`LogCase` of a log replayed on ``rig``; ``noise`` gives a channel's noise level
    (SI) instead of estimating it."""
    chans = tuple(c for c in CHANNELS if c in log.measured and (channels is None or c in channels))
    time = log.run.time
    sigma, source = {}, {}
    encoder = rig.sensors.encoder_resolution
    for c in chans:
        if noise and c in noise:
            sigma[c], source[c] = float(noise[c]), "given"
            continue
        floor = NOISE_FLOOR[c] if c != "theta" else max(NOISE_FLOOR[c], encoder / math.sqrt(12.0))
        sigma[c], source[c] = estimate_noise(log.measured[c], time, floor)
    return LogCase(log, rig, chans, sigma, source)


class Problem:
    """The output-error problem over ``cases`` for ``params`` (the dead time, if among them, is set
    apart: it is given to :meth:`residuals` in whole control samples)."""

    def __init__(self, cases: list[LogCase], params: list[Parameter], *, workers: int | None = None,
                 max_evaluations: int | None = None):
        from pamarm.sim.setup import Setup  # noqa: F401 (the engine is loaded here, not at import)

        self.cases = cases
        self.params = params
        self.continuous = [p for p in params if p.key != DEAD_TIME]
        self.dead = next((p for p in params if p.key == DEAD_TIME), None)
        self.workers = max(1, workers or len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                           else workers or os.cpu_count() or 1)
        self.simulations = 0
        self.max_evaluations = max_evaluations
        self.period = cases[0].rig.controller.sample_period
        self._pool = ThreadPoolExecutor(self.workers) if self.workers > 1 else None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    # one replay ------------------------------------------------------------------------------
    def values(self, z: np.ndarray, dead_samples: int | None, keys: Sequence[Parameter] | None = None) -> dict:
        out = {p.key: p.from_z(float(v)) for p, v in zip(keys or self.continuous, z)}
        if self.dead is not None and dead_samples is not None:
            out[DEAD_TIME] = dead_samples * self.period
        return out

    def simulate(self, case: LogCase, values: dict, channels: Sequence[str] | None = None):
        """(simulated channels at the log's samples, status) of one case."""
        from pamarm.io.logs import sampled
        from pamarm.sim.replay import replay_rows
        from pamarm.sim.setup import Setup
        from pamarm.sim.result import SimulationResult
        from pamarm.sim import signals as S

        rig = with_values(case.rig, values)
        setup = Setup(rig, "none")
        status, rows, _, data, _ = replay_rows(setup, case.log.commands)
        self.simulations += 1
        view = SimulationResult(data[:rows], S.NAMES, S.UNITS, "", "", {}, rig, "replay")
        out = {}
        for c in channels or case.channels:
            col = sampled(view, case.log, c)
            if rows < len(data):  # a replay that stopped: the rest held at its last value, a smooth penalty
                bad = ~np.isfinite(col)
                col[bad] = data[max(rows - 1, 0), S.INDEX[c]] if rows else 0.0
            out[c] = col
        return out, status

    def case_residuals(self, case: LogCase, values: dict, channels: Sequence[str]) -> np.ndarray:
        sim, _ = self.simulate(case, values, [c for c in case.channels if c in channels])
        parts = [(sim[c] - case.log.measured[c]) / case.sigma[c] for c in case.channels if c in channels]
        return np.concatenate(parts) if parts else np.zeros(0)

    def residuals_at(self, values: dict, channels: Sequence[str]) -> np.ndarray:
        parts = self._map(lambda case: self.case_residuals(case, values, channels), self.cases)
        return np.concatenate(parts)

    def _map(self, fn: Callable, items: list) -> list:
        if self._pool is None or len(items) < 2:
            return [fn(x) for x in items]
        return list(self._pool.map(fn, items))

    # the fit in z ----------------------------------------------------------------------------
    def jacobian(self, keys: list[Parameter], z: np.ndarray, r0: np.ndarray, dead: int | None,
                 channels: Sequence[str], fixed: dict) -> np.ndarray:
        """Forward-difference Jacobian of the residuals in z (the other keys at ``fixed``): every
        (column, log) pair is one replay, and they run in parallel threads."""
        hi = np.array([k.z_bounds[1] for k in keys])
        steps = JACOBIAN_STEP * np.maximum(np.abs(z), 1.0)
        steps = np.where(z + steps > hi, -steps, steps)  # step inwards at an upper bound
        tasks = [(j, i) for j in range(len(keys)) for i in range(len(self.cases))]

        def part(task):
            j, i = task
            zz = z.copy()
            zz[j] += steps[j]
            return self.case_residuals(self.cases[i], {**fixed, **self.values(zz, dead, keys)}, channels)

        parts = self._map(part, tasks)
        jac = np.empty((r0.size, len(keys)))
        per = len(self.cases)
        for j in range(len(keys)):
            jac[:, j] = (np.concatenate(parts[j * per:(j + 1) * per]) - r0) / steps[j]
        return jac

    def fit(self, keys: list[Parameter], z0: np.ndarray, dead: int | None, channels: Sequence[str],
            max_nfev: int, fixed: dict | None = None):
        """Bounded least squares over ``keys`` from ``z0`` at dead time ``dead`` (samples), the
        other keys at ``fixed``: (z, cost)."""
        from scipy.optimize import least_squares

        fixed = dict(fixed or {})
        memo: dict[bytes, np.ndarray] = {}

        def res(z):
            key = np.asarray(z, dtype=float).tobytes()
            if key not in memo:
                memo.clear()
                memo[key] = self.residuals_at({**fixed, **self.values(z, dead, keys)}, channels)
            return memo[key]

        def jac(z):
            z = np.asarray(z, dtype=float)
            return self.jacobian(keys, z, res(z), dead, channels, fixed)

        lo = np.array([k.z_bounds[0] for k in keys])
        hi = np.array([k.z_bounds[1] for k in keys])
        z0 = np.minimum(np.maximum(z0, lo), hi)
        result = least_squares(res, z0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=max_nfev,
                               xtol=1e-10, ftol=1e-12, gtol=1e-10)
        return np.asarray(result.x, dtype=float), float(result.cost)


# ------------------------------------------------------------------------------------------------
# the study


@dataclass
class Estimate:
    """One fitted key: value, start, standard error and 95 % interval (SI), identifiable or why not."""

    key: str
    unit: str
    value: float
    initial: float
    stderr: float
    ci95: tuple[float, float]
    identifiable: bool
    reason: str = ""

    def to_json(self) -> dict:
        def num(v):
            return float(v) if v is not None and math.isfinite(v) else None

        return {"value": num(self.value), "initial": num(self.initial), "stderr": num(self.stderr),
                "ci95": [num(self.ci95[0]), num(self.ci95[1])], "identifiable": bool(self.identifiable),
                "unit": self.unit, "reason": self.reason or None}


@dataclass
class Identification:
    """What :func:`identify` found: the estimates by key, the correlation matrix (``keys`` order),
    the Jacobian's singular values, the fit of every log (``fit``) and of the held-out ones
    (``validation``) as {log name: {rms_angle_deg, rms_pressure_kpa, rms_force_n, samples}}, the
    fitted values applied to the base rig (``rig``), and the replays at the optimum by log name."""

    estimates: dict[str, Estimate]
    keys: list[str]
    correlation: np.ndarray
    singular_values: np.ndarray
    fit: dict[str, dict]
    validation: dict[str, dict]
    status: str
    message: str
    rig: Rig
    cases: list[LogCase]
    validation_cases: list[LogCase]
    replays: dict[str, object]
    simulations: int
    seconds: float
    cost: float
    reduced_chi2: float
    starts: list[dict] = field(default_factory=list)
    profile: list[tuple[int, float]] = field(default_factory=list)
    residual_dof: int = 0

    def to_json(self) -> dict:
        corr = [[float(v) if math.isfinite(v) else None for v in row] for row in self.correlation]
        return {
            "status": self.status, "message": self.message,
            "estimates": {k: e.to_json() for k, e in self.estimates.items()},
            "correlation": {"keys": list(self.keys), "matrix": corr},
            "singular_values": [float(v) for v in self.singular_values],
            "fit": self.fit, "validation": self.validation,
            "noise": {c.name: {ch: {"sigma": c.sigma[ch], "unit": "SI", "source": c.sigma_source[ch]}
                               for ch in c.channels} for c in self.cases + self.validation_cases},
            "cost": self.cost, "reduced_chi2": self.reduced_chi2, "simulations": self.simulations,
            "seconds": round(self.seconds, 3), "starts": self.starts,
            "dead_time_profile": [{"samples": d, "cost": c} for d, c in self.profile],
        }


def robust_covariance(jac: np.ndarray, r: np.ndarray, blocks: Sequence[int], inflate: float) -> np.ndarray:
    """The estimates' covariance from the noise-scaled Jacobian ``jac`` and residuals ``r``: the
    larger, key by key, of (JᵀJ)⁻¹ times ``inflate`` (the reduced chi-square when above one) and
    the Newey-West sandwich (JᵀJ)⁻¹ S (JᵀJ)⁻¹, whose S sums the products of the score J_t r_t at
    lags up to L = 4 (N/100)^(2/9) within each channel of each log (``blocks``: their lengths, in
    the order of the rows) with Bartlett weights: residuals correlated in time (a quantised angle
    at rest, a model that misses a slow effect) carry less information than as many white ones,
    and the intervals widen accordingly."""
    a_inv = np.linalg.pinv(jac.T @ jac)
    plain = a_inv * inflate
    meat = np.zeros_like(a_inv)
    row = 0
    for n in blocks:
        g = jac[row:row + n] * r[row:row + n, None]
        row += n
        meat += g.T @ g
        lags = int(4 * (n / 100.0) ** (2.0 / 9.0))
        for lag in range(1, min(lags, n - 1) + 1):
            w = 1.0 - lag / (lags + 1.0)
            c = g[lag:].T @ g[:-lag]
            meat += w * (c + c.T)
    sandwich = a_inv @ meat @ a_inv
    scale = np.sqrt(np.maximum(np.diag(sandwich), 0.0) / np.maximum(np.diag(plain), 1e-300))
    scale = np.maximum(scale, 1.0)  # never narrower than the plain covariance
    return plain * np.outer(scale, scale)


def _correlation(cov: np.ndarray, flat: np.ndarray) -> np.ndarray:
    """The correlation matrix of a covariance; NaN for a parameter the outputs do not depend on."""
    d = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(d, d)
    corr[flat, :] = np.nan
    corr[:, flat] = np.nan
    np.fill_diagonal(corr, 1.0)
    return corr


def _starts(keys: list[Parameter], n: int, seed: int) -> list[np.ndarray]:
    """The starting points in z: the rig's values, then ``n - 1`` points of a Latin hypercube
    over a factor of three either side of them (within the bounds)."""
    z0 = np.array([k.to_z(k.initial) for k in keys])
    out = [z0]
    if n <= 1 or not keys:
        return out
    u = latin_hypercube(n - 1, len(keys), np.random.default_rng(seed))
    for row in u:
        z = []
        for k, ui in zip(keys, row):
            factor = 3.0 ** (2.0 * ui - 1.0)
            v = k.initial * factor if k.initial != 0.0 else k.lower + ui * 3.0 * k.scale
            z.append(k.to_z(min(max(v, k.lower), k.upper)))
        out.append(np.array(z))
    return out


def log_metrics(case: LogCase, result) -> dict:
    """RMS differences of a replay to its log: angle [deg], pressures [kPa] and forces [N] (None
    without those channels), and the samples compared."""
    from pamarm.io.logs import sampled

    def rms(names, factor):
        parts = [sampled(result, case.log, c) - case.log.measured[c] for c in names if c in case.log.measured]
        if not parts:
            return None
        d = np.concatenate(parts)
        d = d[np.isfinite(d)]
        return float(np.sqrt(np.mean(d ** 2)) * factor) if d.size else None

    return {"rms_angle_deg": rms(("theta",), 180.0 / math.pi), "rms_pressure_kpa": rms(PRESSURES, 1e-3),
            "rms_force_n": rms(FORCES, 1.0), "samples": int(case.log.samples)}


def identify(cases: list[LogCase], params: list[Parameter], validation: Sequence[LogCase] = (), *, base: Rig,
             starts: int = 4, seed: int = 0, max_nfev: int = 60, workers: int | None = None,
             stage: bool = True, progress: Callable[[str], None] | None = None) -> Identification:
    """Fit ``params`` to ``cases`` (see the module docstring); ``validation`` cases are only
    predicted. ``base`` is the rig the fitted values are written into. ``progress(text)`` gets
    ``"PHASE: DONE/TOTAL ..."`` lines."""
    from pamarm.io.logs import replay_log

    t0 = _time.perf_counter()
    say = progress or (lambda text: None)
    for c in list(cases) + list(validation):
        if c.log.samples < MIN_FIT_SAMPLES:
            raise IdentifyError(f"{c.log.source}: {c.log.samples} samples; a log needs at least {MIN_FIT_SAMPLES} "
                                f"to be fitted")
    problem = Problem(list(cases), params, workers=workers)
    try:
        period = problem.period
        keys = problem.continuous
        all_channels = tuple(ch for ch in CHANNELS if any(ch in c.channels for c in cases))
        pressures = tuple(ch for ch in PRESSURES if ch in all_channels)
        pneumatic = [k for k in keys if k.section == "pneumatics"]
        staged = bool(stage and pressures and pneumatic and (len(pneumatic) < len(keys) or problem.dead is not None))
        first_keys = pneumatic if staged else keys
        first_channels = pressures if staged else all_channels
        dead0 = int(round(problem.dead.initial / period)) if problem.dead is not None else None
        initial = {k.key: k.initial for k in keys}

        def fit_all(dead, start_values, nfev, fit_keys, channels):
            fixed = {k: v for k, v in start_values.items() if k not in {p.key for p in fit_keys}}
            z = np.array([k.to_z(start_values[k.key]) for k in fit_keys])
            if not fit_keys:
                r = problem.residuals_at({**start_values, **problem.values(np.zeros(0), dead, [])}, channels)
                return dict(start_values), 0.5 * float(r @ r)
            zf, cost = problem.fit(fit_keys, z, dead, channels, nfev, fixed)
            return {**start_values, **{k.key: k.from_z(v) for k, v in zip(fit_keys, zf)}}, cost

        tried: list[dict] = []

        def multistart(fit_keys, start_values, dead, channels, label, offset):
            """Scan a Latin hypercube of :data:`SCAN_PER_KEY` points a key (and the start itself)
            by the cost alone, then fit from the ``starts`` best: a cost with cliffs (a brake that
            sticks or slips) has basins a local fit from one start does not reach."""
            points = _starts(fit_keys, 1 + SCAN_PER_KEY * len(fit_keys), seed + offset) if starts > 1 else \
                _starts(fit_keys, 1, seed)
            fixed = {k: v for k, v in start_values.items() if k not in {p.key for p in fit_keys}}
            scanned = []
            for i, z in enumerate(points):
                if len(points) > 1:
                    say(f"{label} scan: {i}/{len(points)}")
                r = problem.residuals_at({**fixed, **problem.values(z, dead, fit_keys)}, channels)
                scanned.append((0.5 * float(r @ r), i))
            if len(points) > 1:
                say(f"{label} scan: {len(points)}/{len(points)}")
            chosen = [points[i] for _, i in sorted(scanned)[:starts]]
            best_cost, best_values = math.inf, None
            for i, z in enumerate(chosen):
                say(f"{label} starts: {i}/{len(chosen)} (best cost {best_cost:.6g})")
                trial = {**fixed, **{k.key: k.from_z(v) for k, v in zip(fit_keys, z)}}
                values_i, cost_i = fit_all(dead, trial, max_nfev, fit_keys, channels)
                tried.append({"stage": label, "start": {k.key: trial[k.key] for k in fit_keys}, "cost": cost_i,
                              "end": {k.key: values_i[k.key] for k in fit_keys}})
                if cost_i < best_cost:
                    best_cost, best_values = cost_i, values_i
            say(f"{label} starts: {len(chosen)}/{len(chosen)} (best cost {best_cost:.6g})")
            return best_values

        # 1. the first stage (the valve's keys on the pressures, or every key) from several starts
        current = multistart(first_keys, dict(initial), dead0, first_channels, "valve" if staged else "every key", 0)

        def profile(dead_start, values, fit_keys, channels, label):
            """Whole-sample profile of the dead time around ``dead_start``: (best dead, its values,
            {dead: (cost, values)})."""
            lo_d = int(math.ceil(problem.dead.lower / period - 1e-9))
            hi_d = int(math.floor(problem.dead.upper / period + 1e-9))
            seen: dict[int, tuple[float, dict]] = {}
            budget = 2 * max(3, int(math.ceil(0.34 * max(dead_start, 1)))) + 6  # for the progress line only

            def at(d, warm):
                if d not in seen:
                    say(f"{label}: {min(len(seen), budget - 1)}/{budget} fits (now {d} samples)")
                    seen[d] = fit_all(d, warm, max(10, max_nfev // 3), fit_keys, channels)[::-1]
                return seen[d][0]

            d = min(max(dead_start, lo_d), hi_d)
            at(d, values)
            # downhill in whole samples
            while True:
                around = [x for x in (d - 1, d + 1) if lo_d <= x <= hi_d]
                for x in around:
                    at(x, seen[d][1])
                nxt = min(around + [d], key=lambda x: seen[x][0])
                if nxt == d:
                    break
                d = nxt
            best = seen[d][0]
            # outwards until the cost passes the 95 % threshold (or a third of the value beyond)
            reach = max(3, int(math.ceil(0.34 * max(d, 1))))
            for direction in (-1, 1):
                x = d
                while lo_d <= x + direction <= hi_d and abs(x + direction - d) <= reach:
                    x += direction
                    if 2.0 * (at(x, seen[x - direction][1]) - best) > CHI2_95:
                        break
            say(f"{label}: {budget}/{budget} fits (best {d} samples)")
            return d, seen[d][1], seen

        profile_points: dict[int, tuple[float, dict]] = {}
        dead = dead0
        if problem.dead is not None and staged:
            dead, current, _ = profile(dead0, current, first_keys, first_channels, "dead time (first stage)")
        # 2. the other keys (the arm's, the brake's) on every channel with the valve's held, from
        # several starts, then every key together
        others = [k for k in keys if k.section != "pneumatics"]
        if staged and others:
            current = multistart(others, current, dead, all_channels, "arm and brake", 1)
        if staged or problem.dead is None:
            say("every key: 0/1")
            current, cost = fit_all(dead, current, max_nfev, keys, all_channels)
            say("every key: 1/1")
        if problem.dead is not None:
            dead, current, profile_points = profile(dead, current, keys, all_channels, "dead time")
            say("final fit: 0/1")  # the profile's fits are short: the best one to convergence
            current, final = fit_all(dead, current, max_nfev, keys, all_channels)
            profile_points[dead] = (min(final, profile_points[dead][0]), current)
            say("final fit: 1/1")
        values = {**current, **({DEAD_TIME: float(f"{dead * period:.12g}")} if problem.dead is not None else {})}

        # 3. the Jacobian at the optimum: intervals, correlation, identifiability
        say("intervals: 0/1")
        r = problem.residuals_at(values, all_channels)
        cost = 0.5 * float(r @ r)
        zc = np.array([k.to_z(values[k.key]) for k in keys])
        jac = problem.jacobian(keys, zc, r, dead, all_channels, {k: v for k, v in values.items()
                                                                 if k not in {p.key for p in keys}}) \
            if keys else np.zeros((r.size, 0))
        full = jac
        if problem.dead is not None:
            # the dead time's column in its own variable (value / scale), by a central difference
            # over one whole sample each side: for the correlation matrix and the singular values
            step_z = period / problem.dead.scale
            rp = problem.residuals_at({**values, DEAD_TIME: (dead + 1) * period}, all_channels)
            rm = problem.residuals_at({**values, DEAD_TIME: max(dead - 1, 0) * period}, all_channels)
            full = np.column_stack([jac, (rp - rm) / (step_z * (2 if dead > 0 else 1))])
        all_params = keys + ([problem.dead] if problem.dead is not None else [])
        say("intervals: 1/1")
        m, n = full.shape
        dof = max(m - n, 1)
        chi2 = 2.0 * cost / dof
        inflate = max(1.0, chi2)
        sv = np.linalg.svd(full, compute_uv=False) if n else np.zeros(0)
        norms = np.linalg.norm(full, axis=0)
        flat = norms <= 1e-9 * max(float(norms.max()) if n else 0.0, 1e-300)
        corr = _correlation(np.linalg.pinv(full.T @ full) if n else np.zeros((0, 0)), flat)
        # the continuous keys' intervals are conditional on the dead time (whose own interval is
        # its profile); over every dead time inside the profile's interval they are joined
        nc = len(keys)
        blocks = [case.log.samples for case in problem.cases for ch in case.channels if ch in all_channels]
        cov_c = robust_covariance(jac, r, blocks, inflate) if nc else np.zeros((0, 0))
        corr_c = _correlation(cov_c, flat[:nc])
        if nc:  # the matrix reported is the one the marks come from (the continuous keys' block)
            corr[:nc, :nc] = corr_c
        inside = sorted(d for d, (c, _) in profile_points.items()
                        if 2.0 * (c - profile_points[dead][0]) <= CHI2_95) if problem.dead is not None else [dead]
        estimates: dict[str, Estimate] = {}
        for j, p in enumerate(all_params):
            value = values[p.key]
            if p.key == DEAD_TIME:
                low, high = float(f"{inside[0] * period:.12g}"), float(f"{inside[-1] * period:.12g}")
                reach = max(abs(d - dead) for d in profile_points)
                if inside[0] == dead - reach:  # the profile stopped while still inside the threshold
                    low = p.lower
                if inside[-1] == dead + reach:
                    high = p.upper
                stderr = 0.5 * (high - low) / 1.96
                partners = [all_params[i].key for i in range(n) if i != j and not flat[i]
                            and abs(corr[j, i]) > MAX_CORRELATION] if len(inside) > 1 else []
            else:
                var = cov_c[j, j]
                se_z = math.sqrt(var) if var >= 0 and not flat[j] else math.inf
                lows, highs = [], []
                for d in inside:
                    v = values[p.key] if d == dead else profile_points[d][1][p.key]
                    if not math.isfinite(se_z):
                        lows.append(p.lower), highs.append(p.upper)
                    elif p.log:
                        lows.append(v * math.exp(-1.96 * se_z)), highs.append(v * math.exp(1.96 * se_z))
                    else:
                        lows.append(v - 1.96 * se_z * p.scale), highs.append(v + 1.96 * se_z * p.scale)
                low, high = min(lows), max(highs)
                stderr = value * se_z if p.log else se_z * p.scale
                partners = [keys[i].key for i in range(nc) if i != j and not flat[i]
                            and abs(corr_c[j, i]) > MAX_CORRELATION]
                if problem.dead is not None and len(inside) > 1 and not flat[j] and abs(corr[j, n - 1]) > MAX_CORRELATION:
                    partners.append(DEAD_TIME)
            low, high = max(low, p.lower), min(high, p.upper)
            reasons = []
            if flat[j]:
                reasons.append("the outputs of these logs do not depend on it")
            else:
                if not value > 0 or 0.5 * (high - low) > MAX_RELATIVE_HALF_WIDTH * abs(value):
                    reasons.append(f"its 95 % interval is wider than ±{MAX_RELATIVE_HALF_WIDTH:.0%} of its value")
                if partners:
                    reasons.append(f"it is more than {MAX_CORRELATION} correlated with {', '.join(partners)} "
                                   f"(they trade off: the data fix a combination, not each)")
            estimates[p.key] = Estimate(p.key, p.unit, value, p.initial, stderr, (low, high), not reasons,
                                        "; ".join(reasons))
        order = [p.key for p in params]
        perm = [[q.key for q in all_params].index(k) for k in order]
        corr = corr[np.ix_(perm, perm)] if n else corr
        fitted_rig = with_values(base, {k: values[k] for k in order})

        # 4. the replays at the optimum: fit and validation
        replays, fit_metrics, val_metrics = {}, {}, {}
        for group, out in ((cases, fit_metrics), (validation, val_metrics)):
            for c in group:
                rr = replay_log(with_values(c.rig, {k: values[k] for k in order}), c.log, throw=False)
                problem.simulations += 1
                replays[c.name] = rr
                out[c.name] = log_metrics(c, rr)
        bad = [k for k, e in estimates.items() if not e.identifiable]
        failed = [c.name for c in list(cases) + list(validation) if not replays[c.name].ok]
        if failed:
            status, message = "replay_failed", f"the replay at the optimum stops for {', '.join(failed)}"
        elif bad:
            status, message = "partly_identified", f"not identifiable from these logs: {', '.join(bad)}"
        else:
            status, message = "ok", "every parameter identified"
        if chi2 > MAX_REDUCED_CHI2:
            message += (f"; but the model does not explain the logs to their noise (reduced chi-square {chi2:.3g}): "
                        f"check each log's task (a CSV log's comes from the rig), the noise levels, or fit more keys")
        return Identification(
            estimates={k: estimates[k] for k in order}, keys=order, correlation=corr, singular_values=sv,
            fit=fit_metrics, validation=val_metrics, status=status, message=message, rig=fitted_rig,
            cases=list(cases), validation_cases=list(validation), replays=replays,
            simulations=problem.simulations, seconds=_time.perf_counter() - t0, cost=cost, reduced_chi2=chi2,
            starts=tried, profile=sorted((d, c) for d, (c, _) in profile_points.items()), residual_dof=dof)
    finally:
        problem.close()


def synthetic_log(rig: Rig, folder, *, angle_noise_deg: float = 0.01, encoder_deg: float = 360.0 / 16384,
                  pressure_noise_kpa: float = 0.5, force_noise_n: float = 0.3, seed: int = 0) -> None:
    """Write a log of ``rig`` (its task and law) into ``folder`` as a rig would record it, to check
    a fit end to end: ``timeseries.csv`` (from :func:`pamarm.sim.engine.simulate`) with the angle
    given noise and quantised to an encoder's resolution, the pressures and forces given noise
    (standard deviations in the CSV's units), and ``config.toml``."""
    from pathlib import Path

    from pamarm.io.config import rig_to_toml
    from pamarm.io.output import timeseries_csv
    from pamarm.sim import signals as S
    from pamarm.sim.engine import simulate

    result = simulate(rig)
    data = result.data.copy()
    rng = np.random.default_rng(seed)
    n = len(data)
    theta = data[:, S.INDEX["theta"]] + math.radians(angle_noise_deg) * rng.standard_normal(n)
    q = math.radians(encoder_deg)
    data[:, S.INDEX["theta"]] = q * np.floor(theta / q + 0.5) if q > 0 else theta
    for name in PRESSURES:
        data[:, S.INDEX[name]] += 1e3 * pressure_noise_kpa * rng.standard_normal(n)
    for name in FORCES:
        data[:, S.INDEX[name]] += force_noise_n * rng.standard_normal(n)
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    (out / "timeseries.csv").write_text(timeseries_csv(data), encoding="utf-8")
    (out / "config.toml").write_text(rig_to_toml(rig), encoding="utf-8")


#: ``--noise`` channels: name -> (signals, factor from the unit typed to SI)
NOISE_CHANNELS = {"angle_deg": (("theta",), math.pi / 180.0), "pressure_kpa": (PRESSURES, 1e3),
                  "force_n": (FORCES, 1.0)}


def parse_noise(items: Sequence[str] | dict | None, label: str = "--noise") -> dict[str, float]:
    """``["angle_deg=0.01", "pressure_kpa=0.5"]`` (or a mapping) to noise levels by signal (SI)."""
    if not items:
        return {}
    pairs = list(items.items()) if isinstance(items, dict) else []
    if not isinstance(items, dict):
        for item in items:
            name, sep, text = str(item).partition("=")
            if not sep:
                raise IdentifyError(f"{label} {item}: expected CHANNEL=SIGMA with CHANNEL one of "
                                    f"{', '.join(NOISE_CHANNELS)}")
            pairs.append((name.strip(), text.strip()))
    out = {}
    for name, text in pairs:
        if name not in NOISE_CHANNELS:
            raise IdentifyError(f"{label} {name}={text}: unknown channel {name!r}; known: {', '.join(NOISE_CHANNELS)}")
        try:
            v = float(text)
        except (TypeError, ValueError):
            raise IdentifyError(f"{label} {name}={text}: the noise level must be a number") from None
        if not (math.isfinite(v) and v > 0):
            raise IdentifyError(f"{label} {name}={text}: the noise level must be a positive number")
        signals, factor = NOISE_CHANNELS[name]
        for s in signals:
            out[s] = v * factor
    return out


def prepare(logs: Sequence, validate: Sequence = (), keys: Sequence[str] | None = None, rig: Rig | None = None,
            noise: dict | None = None, limit: int | None = None, label: str = "--params",
            rig_label: str = "--rig"):
    """(cases, validation cases, parameters, base rig) of an identification: the base rig is
    ``rig``, else the first log's config.toml; every log is replayed on the base rig with the task
    of its own config.toml (:func:`pamarm.io.logs.task_rig`), and the parameters' starting values
    and bounds are the base rig's."""
    from pamarm._files import CSV_FILE_LIMIT
    from pamarm.io.logs import find_log_file, load_log, task_rig

    if not logs:
        raise IdentifyError("name at least one LOG to fit (a pamarm run --out or simulate --out folder, or a CSV)")
    base = rig
    if base is None:
        _, config = find_log_file(logs[0])
        if config is None:
            raise IdentifyError(f"{logs[0]}: a CSV log has no config.toml beside it: give the rig it was recorded "
                                f"on ({rig_label})")
        from pamarm.io.config import load_rig

        base = load_rig(config)
    keys = list(keys) if keys else list(DEFAULT_KEYS)
    if len(set(keys)) != len(keys):
        raise IdentifyError(f"{label} {','.join(keys)}: a key is named twice")
    params = [parameter(k, base, label) for k in keys]

    def load(paths):
        out = []
        for p in paths:
            log = load_log(p, base if find_log_file(p)[1] is None else None,
                           limit=limit or CSV_FILE_LIMIT, min_samples=MIN_FIT_SAMPLES)
            own = log.rig.controller.sample_period if log.rig is not None else base.controller.sample_period
            if abs(own - base.controller.sample_period) > 1e-12 * own:
                raise IdentifyError(f"{log.source}: recorded at controller.sample_period = {own:g} s, but the rig's "
                                    f"is {base.controller.sample_period:g} s: the replay runs at the rig's rate")
            case_rig = task_rig(base, log)
            out.append(make_case(log, case_rig, noise))
        names = [c.name for c in out]
        return out, names

    cases, names = load(logs)
    val, vnames = load(validate)
    seen = set()
    for c in cases + val:  # distinct names for the report and the JSON
        name, i = c.name, 2
        while name in seen:
            name, i = f"{c.name}-{i}", i + 1
        seen.add(name)
        if name != c.name:
            object.__setattr__(c.log, "name", name)
    return cases, val, params, base
