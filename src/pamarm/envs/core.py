"""What the environments share: the scenario distribution, the observation's layout and scales,
and :class:`ArmBatch`, copies of the rig stepped together by :func:`pamarm.sim.stepping.step_rows`.

The single environments are a batch of one; the vectorised one is a batch of many. Nothing here
imports Gymnasium: the spaces are built in :mod:`pamarm.envs.arm`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pamarm.errors import ParameterError
from pamarm.units import RAD_PER_DEG

#: The observation's entries in order: the rig's sensors (:class:`pamarm.models.sensors.Frame`) and
#: the target; each is the SI value divided by its scale (:func:`observation_scales`).
OBSERVATION_NAMES = ("angle", "velocity", "force_flexor", "force_extensor", "pressure_flexor", "pressure_extensor",
                     "target")
#: units of the observation's entries before scaling
OBSERVATION_UNITS = ("rad", "rad/s", "N", "N", "Pa", "Pa", "rad")
#: velocity and force scales [rad/s, N]: a normalised entry of about one in the paper's case
VELOCITY_SCALE = 10.0
FORCE_SCALE = 1000.0
#: every scaled entry is clipped to ± this (angles to ± π): far beyond what the rig can reach
OBSERVATION_BOUND = 10.0

#: tries at drawing a feasible scenario before giving up
MAX_DRAWS = 100


def observation_scales(rig) -> np.ndarray:
    """The scale of each observation entry (SI value / scale = the entry): angle 1 rad, velocity
    :data:`VELOCITY_SCALE`, forces :data:`FORCE_SCALE`, pressures ``pneumatics.max_pressure``
    (gauge), target 1 rad."""
    pmax = rig.pneumatics.max_pressure
    return np.array([1.0, VELOCITY_SCALE, FORCE_SCALE, FORCE_SCALE, pmax, pmax, 1.0])


def observation_bounds() -> tuple[np.ndarray, np.ndarray]:
    high = np.array([math.pi, OBSERVATION_BOUND, OBSERVATION_BOUND, OBSERVATION_BOUND, OBSERVATION_BOUND,
                     OBSERVATION_BOUND, math.pi])
    return -high, high


def _span(name: str, value, lo: float, hi: float) -> tuple[float, float]:
    """A scenario entry: a number, or a (low, high) range drawn uniformly."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        low = high = float(value)
    elif isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2:
        low, high = (float(v) for v in value)
    else:
        raise ParameterError(f"scenarios {name} = {value!r}: expected a number or a (low, high) pair")
    if not (math.isfinite(low) and math.isfinite(high)) or low > high or low < lo or high > hi:
        raise ParameterError(f"scenarios {name} = {value!r}: expected low <= high within [{lo:g}, {hi:g}]")
    return low, high


@dataclass(frozen=True)
class Scenario:
    """One episode's task: load weight [N], target angle [rad], joint stiffness [N m/rad]."""

    load: float
    target: float
    stiffness: float

    def describe(self) -> dict[str, float]:
        return {"load_n": self.load, "target_deg": self.target / RAD_PER_DEG,
                "stiffness_nm_per_deg": self.stiffness * RAD_PER_DEG}


class ScenarioDistribution:
    """Where each episode's task is drawn from: ``load_n``, ``target_deg`` and
    ``stiffness_nm_per_deg`` (units at the boundary, as on the command line), each a number or a
    (low, high) range drawn uniformly; a key not given is the rig's. A draw the pressure controller
    cannot realise (a muscle slack or over-pressurised) is drawn again.

    ``ScenarioDistribution.from_value(None, rig)`` is the rig's own case (the paper's by default);
    a mapping gives the keys above.
    """

    KEYS = {"load_n": (0.0, 1000.0), "target_deg": (-180.0, 180.0), "stiffness_nm_per_deg": (1e-3 * RAD_PER_DEG, 1e3 * RAD_PER_DEG)}

    def __init__(self, rig, **spans):
        unknown = sorted(set(spans) - set(self.KEYS))
        if unknown:
            raise ParameterError(f"scenarios: unknown key {unknown[0]!r}; allowed: {', '.join(self.KEYS)}")
        own = {"load_n": rig.task.load, "target_deg": rig.task.target / RAD_PER_DEG,
               "stiffness_nm_per_deg": rig.task.stiffness * RAD_PER_DEG}
        self.spans = {k: _span(k, spans.get(k, own[k]), *self.KEYS[k]) for k in self.KEYS}

    @classmethod
    def from_value(cls, value, rig) -> "ScenarioDistribution":
        if value is None:
            return cls(rig)
        if isinstance(value, ScenarioDistribution):
            return value
        if isinstance(value, Mapping):
            return cls(rig, **value)
        raise ParameterError(f"scenarios = {value!r}: expected None (the rig's case) or a mapping of load_n, "
                             "target_deg and stiffness_nm_per_deg to numbers or (low, high) ranges")

    @property
    def fixed(self) -> bool:
        """Whether every draw is the same scenario."""
        return all(lo == hi for lo, hi in self.spans.values())

    def draw(self, rng: np.random.Generator) -> Scenario:
        values = {k: (lo if lo == hi else float(rng.uniform(lo, hi))) for k, (lo, hi) in self.spans.items()}
        return Scenario(values["load_n"], values["target_deg"] * RAD_PER_DEG,
                        values["stiffness_nm_per_deg"] / RAD_PER_DEG)

    def __repr__(self) -> str:
        return "ScenarioDistribution(" + ", ".join(f"{k}={lo:g}" if lo == hi else f"{k}=({lo:g}, {hi:g})"
                                                  for k, (lo, hi) in self.spans.items()) + ")"


@dataclass(frozen=True)
class Episode:
    """What an episode's scenario sets in the plant and the controller: the rig with the scenario's
    task, the load's inertia and gravity moment, and the pressure controller's initial and target
    pressures (gauge) [Pa]."""

    scenario: Scenario
    rig: Any
    inertia: float
    gravity_moment: float
    p_initial: tuple[float, float]
    p_target: tuple[float, float]


class ArmBatch:
    """``n`` copies of ``rig``'s plant, each with its own episode, stepped together.

    ``duration``: an episode's length [s] (default ``sim.duration``); ``samples_per_action``: the
    control samples an action is held over; ``record``: keep each row's trace of every control
    sample (:data:`pamarm.sim.stepping.TRACE_FIELDS`) for :meth:`episode_metrics`.
    """

    def __init__(self, rig, n: int, *, scenarios=None, duration: float | None = None, samples_per_action: int = 1,
                 record: bool = False):
        from pamarm.sim.setup import Setup
        from pamarm.sim.stepping import N_STATE

        if rig.sim.integrator != "fixed":
            raise ParameterError(f"sim.integrator = {rig.sim.integrator!r}: the environments step the fixed-step "
                                 "scheme; set sim.integrator = \"fixed\"")
        if isinstance(samples_per_action, bool) or not isinstance(samples_per_action, (int, np.integer)) \
                or samples_per_action < 1:
            raise ParameterError(f"act_every = {samples_per_action!r}: expected a whole number of control samples >= 1")
        period = rig.controller.sample_period
        duration = rig.sim.duration if duration is None else duration
        if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not math.isfinite(duration) \
                or duration <= 0:
            raise ParameterError(f"duration = {duration!r}: expected a positive number of seconds")
        horizon = int(round(duration / period))
        if horizon < 1 or horizon % samples_per_action:
            raise ParameterError(f"duration = {duration:g} s is {horizon} control samples of {period * 1e3:g} ms: "
                                 f"expected a positive multiple of act_every = {samples_per_action}")
        self.rig = rig
        self.setup = Setup(rig, "none")
        self.scenarios = ScenarioDistribution.from_value(scenarios, rig)
        self.n = int(n)
        self.horizon = horizon
        self.samples_per_action = int(samples_per_action)
        self.period = period
        self._episodes: dict[Scenario, Episode] = {}
        s = self.setup
        d = s.delay_periods
        self.state = np.zeros((n, N_STATE))
        self.load = np.zeros((n, 2))
        self.target = np.zeros(n)
        self.p_target = np.zeros((n, 2))
        self.ring = np.zeros((n, d + 1, 2))
        self.slot = np.zeros(n, dtype=np.int64)
        self.sample = np.zeros(n, dtype=np.int64)
        self.previous_angle = np.full(n, math.nan)
        self.work = np.zeros((n, 4))
        self.totals = np.zeros((n, 3))
        self.frames = np.zeros((n, 6))
        self.status = np.zeros(n, dtype=np.int64)
        self.fresh = np.zeros(n, dtype=np.bool_)
        self.trace = np.zeros((n, horizon + 1 if record else 0, 5))
        self.episodes: list[Episode | None] = [None] * n
        sens = rig.sensors
        self.noisy = not (sens.angle_noise == 0.0 and sens.force_noise == 0.0 and sens.pressure_noise == 0.0)
        self._no_noise = np.zeros((0, 0, 5))
        s = self.setup
        self._args_before = (s.scheme, s.plant, s.driver, s.drive_substeps, s.packed_table, s.map_voltage, s.map_yield,
                             s.delay_periods, s.steps_per_period, self.samples_per_action, self.horizon, self.state,
                             self.load, self.target, self.ring, self.slot, self.sample, self.previous_angle,
                             self.work, self.totals)
        self._args_after = (self.frames, self.status, self.trace)
        self._entry = None

    # --- episodes ---------------------------------------------------------------------------------
    def episode(self, scenario: Scenario) -> Episode:
        """The :class:`Episode` of ``scenario`` (cached: a fixed distribution pays once); raises
        :class:`~pamarm.control.pressure.InfeasibleError` if the pressure controller cannot realise it."""
        ep = self._episodes.get(scenario)
        if ep is None:
            from pamarm.control.pressure import PressureController
            from pamarm.study.scenarios import Scenario as StudyScenario, scenario_rig

            rig = scenario_rig(self.rig, StudyScenario("episode", scenario.load, scenario.target, scenario.stiffness))
            pc = PressureController(rig, self.setup.table)
            ep = Episode(scenario, rig, rig.inertia, rig.gravity_moment,
                         (float(pc.initial.flexor), float(pc.initial.extensor)),
                         (float(pc.target.flexor), float(pc.target.extensor)))
            if len(self._episodes) < 4096:
                self._episodes[scenario] = ep
        return ep

    def draw_episode(self, rng: np.random.Generator) -> Episode:
        from pamarm.control.pressure import InfeasibleError

        last = None
        tries = 1 if self.scenarios.fixed else MAX_DRAWS
        for _ in range(tries):
            try:
                return self.episode(self.scenarios.draw(rng))
            except (InfeasibleError, ParameterError) as exc:
                last = exc
        raise ParameterError(f"scenarios {self.scenarios!r}: no feasible scenario in {tries} draw{'s' if tries > 1 else ''}; "
                             f"last: {last}")

    def reset_row(self, i: int, episode: Episode) -> None:
        """Put row ``i`` at rest at the initial angle with the episode's initial pressures (as the
        kernel starts a run); it is sensed, not stepped, by the next :meth:`step`."""
        from pamarm._jit import python_function
        from pamarm.sim.model import initial_state
        from pamarm.sim.stepping import store_state

        # the kernel's own start and the stepping's own layout, in plain Python (no compiled entry)
        start = python_function(initial_state)(self.setup.plant, *episode.p_initial)
        python_function(store_state)(self.state, i, start)
        self.load[i] = (episode.inertia, episode.gravity_moment)
        self.target[i] = episode.scenario.target
        self.p_target[i] = episode.p_target
        self.ring[i, :, 0] = episode.p_initial[0]
        self.ring[i, :, 1] = episode.p_initial[1]
        self.slot[i] = 0
        self.sample[i] = 0
        self.previous_angle[i] = math.nan
        self.work[i] = 0.0
        self.totals[i] = 0.0
        if self.trace.shape[1]:
            self.trace[i] = 0.0
        self.fresh[i] = True
        self.episodes[i] = episode

    # --- stepping ---------------------------------------------------------------------------------
    def step(self, commands: np.ndarray, rng: np.random.Generator | None) -> None:
        """Step every row by one action (``commands``: (n, 3) pressure commands [Pa gauge] and brake
        voltage [V], float64; ignored for fresh rows); the frames, status, totals and samples are
        updated in place. ``rng`` draws the sensor noise (when the rig has any)."""
        noise = rng.standard_normal((self.n, self.samples_per_action, 5)) if self.noisy else self._no_noise
        args = self._args_before + (commands, self.fresh, noise) + self._args_after
        if self._entry is None:  # the compiled entry, resolved once (the arrays keep their types)
            from pamarm.sim.stepping import step_rows_entry

            self._entry = step_rows_entry(args)
        self._entry(*args)
        self.fresh[:] = False

    def observations(self) -> np.ndarray:
        """(n, 7): each row's frame and target, in SI units (unscaled)."""
        return np.concatenate([self.frames, self.target[:, None]], axis=1)

    def episode_metrics(self, i: int = 0) -> dict[str, float]:
        """The metrics of row ``i``'s episode so far, by :mod:`pamarm.metrics` over its trace (the
        keys of ``pamarm simulate --json``; needs ``record``)."""
        from pamarm.metrics import brake_metrics, step_metrics

        if not self.trace.shape[1]:
            raise ParameterError("episode metrics need the environment's trace: create it with record=True")
        rows = int(self.sample[i]) + (1 if self.sample[i] == self.horizon else 0)
        rows = max(rows, 1)
        t = self.trace[i, :rows]
        time = np.arange(rows) * self.period
        ep = self.episodes[i]
        out = step_metrics(time, t[:, 0], ep.scenario.target, self.rig.task.initial_angle,
                           self.rig.sim.settle_band)
        out.update(brake_metrics(time, t[:, 1], t[:, 2], t[:, 3], t[:, 4]))
        return out
