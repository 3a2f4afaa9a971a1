"""The vectorised environment: ``num_envs`` copies of ``BrakeStep-v0`` or ``MuscleArm-v0`` stepped in
one compiled call (:func:`pamarm.sim.stepping.step_rows`), not as Python sub-environments.

It follows Gymnasium's ``NEXT_STEP`` autoreset: the step that ends a copy's episode returns its
last observation with ``terminated`` or ``truncated`` set; the copy's next step ignores its action,
resets it (a new scenario drawn) and returns its first observation with reward 0 and neither flag
set. Every copy's episode is the single environment's (the same task, observation, reward and
scales); the info holds each copy's running J_v and J_e. One random generator, seeded by
``reset(seed=...)``, draws every copy's scenarios and sensor noise, in copy order.
"""

from __future__ import annotations

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from pamarm.envs.arm import _weight, action_space, observation_space, scaled_observation
from pamarm.envs.core import ArmBatch, observation_bounds, observation_scales
from pamarm.errors import ParameterError
from pamarm.io.rigs import resolve_rig


class ArmVectorEnv(VectorEnv):
    """``num_envs`` copies of the arm's step task (see the module docstring); the keyword arguments
    are those of :class:`pamarm.envs.arm.ArmEnv` (a Box observation only)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}
    pressure_actions = False

    def __init__(self, num_envs: int = 1, rig=None, *, overrides=None, scenarios=None, duration: float | None = None,
                 act_every: int = 1, speed_weight: float = 1.0, error_weight: float = 1.0,
                 energy_weight: float = 0.0, dtype=np.float32, record: bool = False):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ParameterError(f"num_envs = {num_envs!r}: expected a whole number >= 1")
        self.rig = resolve_rig(rig, overrides)
        if np.dtype(dtype) not in (np.float32, np.float64):
            raise ParameterError(f"dtype = {dtype!r}: expected numpy.float32 or numpy.float64")
        self.num_envs = int(num_envs)
        self.weights = np.array([_weight("speed_weight", speed_weight), _weight("error_weight", error_weight),
                                 _weight("energy_weight", energy_weight)])
        self.batch = ArmBatch(self.rig, self.num_envs, scenarios=scenarios, duration=duration,
                              samples_per_action=act_every, record=record)
        self.dtype = np.dtype(dtype)
        self.scales = observation_scales(self.rig)
        self.low, self.high = observation_bounds()
        self.single_observation_space = observation_space("box", self.dtype)
        self.single_action_space = action_space(self.pressure_actions, self.dtype)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.max_voltage = self.rig.brake.max_voltage
        self.max_pressure = self.rig.pneumatics.max_pressure
        self._commands = np.zeros((self.num_envs, 3))
        self._last_totals = np.zeros((self.num_envs, 3))
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        b = self.batch
        for i in range(self.num_envs):
            b.reset_row(i, b.draw_episode(self.np_random))
        b.step(self._commands, self.np_random)
        self._last_totals[:] = 0.0
        self._autoreset[:] = False
        return self._observations(), self._infos()

    def step(self, actions):
        b = self.batch
        a = np.clip(np.asarray(actions, dtype=float).reshape(self.num_envs, -1), 0.0, 1.0)
        resetting = self._autoreset.copy()
        for i in np.flatnonzero(resetting):
            b.reset_row(int(i), b.draw_episode(self.np_random))
            self._last_totals[i] = 0.0
        c = self._commands
        if self.pressure_actions:
            c[:, :2] = a[:, :2] * self.max_pressure
            c[:, 2] = a[:, 2] * self.max_voltage
        else:
            c[:, :2] = b.p_target
            c[:, 2] = a[:, 0] * self.max_voltage
        b.step(c, self.np_random)
        delta = b.totals - self._last_totals
        self._last_totals[:] = b.totals
        rewards = -(delta @ self.weights)
        terminated = (b.status != 0) & ~resetting
        truncated = (b.sample >= b.horizon) & ~terminated & ~resetting
        self._autoreset = terminated | truncated
        return self._observations(), rewards, terminated, truncated, self._infos()

    def _observations(self):
        return scaled_observation(self.batch.observations(), self.scales, self.low, self.high, self.dtype, "box",
                                  single=False)

    def _infos(self) -> dict:
        b = self.batch
        return {"time_s": b.sample * b.period, "speed_integral_rad": b.totals[:, 0].copy(),
                "difference_area_rad_s": b.totals[:, 1].copy()}


class BrakeStepVectorEnv(ArmVectorEnv):
    """``gymnasium.make_vec("pamarm/BrakeStep-v0", num_envs, vectorization_mode="vector_entry_point")``."""

    pressure_actions = False


class MuscleArmVectorEnv(ArmVectorEnv):
    """``gymnasium.make_vec("pamarm/MuscleArm-v0", num_envs, vectorization_mode="vector_entry_point")``."""

    pressure_actions = True
