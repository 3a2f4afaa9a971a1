"""The Gymnasium environments: ``pamarm/BrakeStep-v0`` and ``pamarm/MuscleArm-v0``.

Both run the paper's step task on the rig's plant, stepped by the compiled control tick of the
simulation kernel (:mod:`pamarm.sim.stepping`) at the rig's control period (``act_every`` samples
per action). An episode is one step from rest at the initial angle to the target, drawn with the
load and the joint stiffness from the scenario distribution (the rig's own case, the paper's, by
default); it is truncated at ``duration`` and terminated only if the plant fails (a non-finite
state, a chamber at zero absolute pressure, the angle outside the end stops).

* ``BrakeStep-v0``: the pressure controller runs as in the paper (a feed-forward step to the
  target's pressures at t = 0, through the valves' dead time and lag); the action is the brake
  command, ``[0, 1]`` of ``brake.max_voltage``. The brake can only resist motion, whatever the
  command: the semi-active constraint holds by construction.
* ``MuscleArm-v0``: the action is both pressure commands (``[0, 1]`` of
  ``pneumatics.max_pressure``, gauge) and the brake command, for learning the whole controller.

The observation is what the rig's sensors give plus the target (:data:`OBSERVATION_NAMES`), each
divided by its scale (:func:`~pamarm.envs.core.observation_scales`) and clipped to the space: a Box,
or with ``observation="dict"`` a Dict of one-element Boxes by name. The reward of an action is

    −(speed_weight ΔJ_v + error_weight ΔJ_e + energy_weight ΔE_coil)

with ΔJ_v = Σ|θ_{k+1} − θ_k| and ΔJ_e = Σ T (|θd − θ_k| + |θd − θ_{k+1}|)/2 over its control
samples (the paper's J_v and J_e as :mod:`pamarm.metrics` computes them, so an episode's return
is −(J_v + w J_e) of ``pamarm simulate``), and E_coil the coil's Joule energy R i² T at the current
the commanded yield torque needs (i = I_rated T_y,cmd/(T_max − T_off)).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pamarm.envs.core import OBSERVATION_NAMES, ArmBatch, observation_bounds, observation_scales
from pamarm.errors import ParameterError
from pamarm.io.rigs import resolve_rig

OBSERVATION_KINDS = ("box", "dict")
#: the plant's status codes by name (:class:`pamarm.sim.status.Status`)
STATUS_NAMES = ("ok", "nonfinite", "pressure", "angle")


def _weight(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ParameterError(f"{name} = {value!r}: expected a finite number >= 0")
    return float(value)


class ArmEnv(gym.Env):
    """The common part of both environments (see the module docstring); ``pressure_actions``
    selects MuscleArm's action."""

    metadata = {"render_modes": []}
    pressure_actions = False

    def __init__(self, rig=None, *, overrides=None, scenarios=None, duration: float | None = None,
                 act_every: int = 1, speed_weight: float = 1.0, error_weight: float = 1.0,
                 energy_weight: float = 0.0, observation: str = "box", dtype=np.float32, record: bool = True):
        self.rig = resolve_rig(rig, overrides)
        if observation not in OBSERVATION_KINDS:
            raise ParameterError(f"observation = {observation!r}: expected one of {', '.join(OBSERVATION_KINDS)}")
        if np.dtype(dtype) not in (np.float32, np.float64):
            raise ParameterError(f"dtype = {dtype!r}: expected numpy.float32 or numpy.float64")
        self.weights = (_weight("speed_weight", speed_weight), _weight("error_weight", error_weight),
                        _weight("energy_weight", energy_weight))
        self.batch = ArmBatch(self.rig, 1, scenarios=scenarios, duration=duration, samples_per_action=act_every,
                              record=record)
        self.act_every = self.batch.samples_per_action
        self.dtype = np.dtype(dtype)
        self.observation_kind = observation
        self.scales = observation_scales(self.rig)
        self.low, self.high = observation_bounds()
        self.observation_space = observation_space(observation, self.dtype)
        self.action_space = action_space(self.pressure_actions, self.dtype)
        self.max_voltage = self.rig.brake.max_voltage
        self.max_pressure = self.rig.pneumatics.max_pressure
        self._commands = np.zeros((1, 3))
        self._last_totals = np.zeros(3)

    # --- the Gymnasium interface --------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode: a scenario drawn from the distribution (``options={"scenario":
        Scenario(...)}`` sets one), the arm at rest at the initial angle."""
        super().reset(seed=seed)
        b = self.batch
        given = (options or {}).get("scenario")
        episode = b.episode(given) if given is not None else b.draw_episode(self.np_random)
        b.reset_row(0, episode)
        b.step(self._commands, self.np_random)
        self._last_totals[:] = 0.0
        return self._observation(), self._info(reset=True)

    def step(self, action):
        b = self.batch
        c = self._commands
        a = np.asarray(action, dtype=float).reshape(-1)
        if self.pressure_actions:
            a = np.clip(a, 0.0, 1.0)
            c[0, 0], c[0, 1], c[0, 2] = a[0] * self.max_pressure, a[1] * self.max_pressure, a[2] * self.max_voltage
        else:
            c[0, 0], c[0, 1] = b.p_target[0]
            c[0, 2] = min(max(float(a[0]), 0.0), 1.0) * self.max_voltage
        b.step(c, self.np_random)
        totals = b.totals[0]
        delta = totals - self._last_totals
        self._last_totals[:] = totals
        wv, we, wb = self.weights
        reward = -(wv * delta[0] + we * delta[1] + wb * delta[2])
        terminated = bool(b.status[0] != 0)
        truncated = bool(not terminated and b.sample[0] >= b.horizon)
        return self._observation(), float(reward), terminated, truncated, self._info()

    # --- helpers -----------------------------------------------------------------------------------
    def _observation(self):
        return scaled_observation(self.batch.observations(), self.scales, self.low, self.high, self.dtype,
                                  self.observation_kind, single=True)

    def _info(self, reset: bool = False) -> dict:
        b = self.batch
        speed, area, coil = b.totals[0].tolist()
        info = {"time_s": int(b.sample[0]) * b.period, "speed_integral_rad": speed, "difference_area_rad_s": area,
                "coil_energy_j": coil, "status": STATUS_NAMES[int(b.status[0])]}
        if reset:
            info["scenario"] = b.episodes[0].scenario.describe()
        return info

    @property
    def episode(self):
        """The current episode (:class:`~pamarm.envs.core.Episode`: scenario, rig, pressures)."""
        return self.batch.episodes[0]

    def episode_metrics(self) -> dict[str, float]:
        """The metrics of the episode so far, by the code that scores ``pamarm simulate`` and
        ``pamarm compare`` (:mod:`pamarm.metrics`)."""
        return self.batch.episode_metrics(0)

    def unscale(self, observation) -> np.ndarray:
        """An observation (Box or Dict) back in SI units, in :data:`OBSERVATION_NAMES` order."""
        if isinstance(observation, dict):
            observation = np.array([float(np.asarray(observation[k]).reshape(-1)[0]) for k in OBSERVATION_NAMES])
        return np.asarray(observation, dtype=float).reshape(-1) * self.scales


class BrakeStepEnv(ArmEnv):
    """``pamarm/BrakeStep-v0``: the paper's step task; the action is the brake command (see
    :mod:`pamarm.envs.arm`)."""

    pressure_actions = False


class MuscleArmEnv(ArmEnv):
    """``pamarm/MuscleArm-v0``: the step task with both pressure commands and the brake command in
    the action (see :mod:`pamarm.envs.arm`)."""

    pressure_actions = True


def observation_space(kind: str, dtype) -> spaces.Space:
    low, high = observation_bounds()
    if kind == "dict":
        return spaces.Dict({name: spaces.Box(np.array([lo], dtype=dtype), np.array([hi], dtype=dtype), dtype=dtype)
                            for name, lo, hi in zip(OBSERVATION_NAMES, low, high)})
    return spaces.Box(low.astype(dtype), high.astype(dtype), dtype=dtype)


def action_space(pressures: bool, dtype) -> spaces.Box:
    n = 3 if pressures else 1
    return spaces.Box(np.zeros(n, dtype=dtype), np.ones(n, dtype=dtype), dtype=dtype)


def scaled_observation(raw: np.ndarray, scales, low, high, dtype, kind: str, single: bool):
    """Observations from SI rows (n, 7): scaled, clipped to the space and cast; a non-finite entry
    (a failed plant) reads as zero."""
    obs = raw / scales
    if not np.isfinite(obs).all():
        obs = np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)
    obs = np.minimum(np.maximum(obs, low, out=obs), high, out=obs).astype(dtype)
    if single:
        obs = obs[0]
    if kind == "dict":
        return {name: obs[..., j:j + 1] for j, name in enumerate(OBSERVATION_NAMES)}
    return obs
