"""The brake laws as policies, and episodes scored as ``pamarm compare`` scores runs.

:class:`LawPolicy` runs a registered brake law (:mod:`pamarm.control.registry`: the paper's energy
law and every other) on an environment's observations: the observation back in SI units is the
sensor frame the law reads on the rig, and :class:`~pamarm.control.laws.BrakeController` is the
very object the simulation kernel's law step and the real-time runtime run. In ``MuscleArm-v0`` it
also gives the pressure controller's commands (the paper's whole controller).

:func:`evaluate` runs episodes of a policy and returns, for each, the raw metrics of
``pamarm compare`` (:data:`pamarm.study.compare.RAW_KEYS`, from the episode's trace by
:mod:`pamarm.metrics`) and, against the brake-off law run on the same scenario, its ratios
(``jv_ratio``, ``je_ratio``, ``settling_ratio``: :func:`pamarm.study.compare.normalise`).
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from pamarm.errors import ParameterError


class LawPolicy:
    """A registered brake law as a policy for ``env`` (a single environment): call
    :meth:`reset` at the start of each episode, then ``policy(observation)`` gives the action.

    ``law``: a registered name (``"energy"``, the paper's; ``"none"``: brake off; ...). The law's
    settings are the episode's rig's (the scenario's task, the rig's ``[controller]``).
    """

    def __init__(self, env, law: str = "energy"):
        from pamarm.control.registry import get_law

        get_law(law)
        self.env = env.unwrapped
        self.law = law
        self.controller = None
        self._controllers: dict = {}

    def reset(self) -> None:
        """Take the new episode's scenario (its target, load and pressures) and clear the law's state."""
        from pamarm.control.laws import BrakeController

        ep = self.env.episode
        controller = self._controllers.get(ep.scenario)
        if controller is None:
            from pamarm.control.pressure import PressureController

            target = PressureController(ep.rig, self.env.batch.setup.table).target
            controller = BrakeController(ep.rig, target.area_slope_flexor, target.area_slope_extensor, self.law,
                                         target.resistance_slope_flexor, target.resistance_slope_extensor)
            self._controllers[ep.scenario] = controller
        controller.reset()
        self.controller = controller

    def __call__(self, observation) -> np.ndarray:
        if self.controller is None:
            raise ParameterError("LawPolicy: call reset() at the start of each episode")
        env = self.env
        frame = env.unscale(observation)[:6]
        voltage = self.controller.step(frame)
        brake = voltage / env.max_voltage
        if env.pressure_actions:
            p1, p2 = env.episode.p_target
            action = [p1 / env.max_pressure, p2 / env.max_pressure, brake]
        else:
            action = [brake]
        return np.array(action, dtype=env.action_space.dtype)


def run_episode(env, policy: Callable, *, seed: int | None = None, options: dict | None = None) -> dict[str, Any]:
    """One episode of ``policy`` (an observation → action callable; a :class:`LawPolicy` is reset
    at the start) in the single environment ``env``: its return, length, scenario, status and
    metrics (:meth:`pamarm.envs.arm.ArmEnv.episode_metrics`)."""
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset()
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, step_info = env.step(policy(obs))
        total += reward
        steps += 1
        if terminated or truncated:
            break
    unwrapped = env.unwrapped
    return {"return": total, "steps": steps, "status": step_info["status"], **info["scenario"],
            **unwrapped.episode_metrics()}


def evaluate(env, policies: dict[str, Callable] | Callable, *, episodes: int = 1, seed: int = 0) -> list[dict]:
    """Score ``policies`` (name → policy, or one policy) over ``episodes`` episodes of ``env``, the
    same scenarios for each (reset seeds ``seed``, ``seed + 1``, ...), with the brake-off law on
    each scenario as the reference. One row per policy and episode: ``policy``, ``episode``, the
    scenario, ``return``, the raw metrics of ``pamarm compare`` and its ratios to the brake-off run."""
    from pamarm.study.compare import NORMALISED_KEYS, RAW_KEYS, normalise

    if callable(policies):
        policies = {"policy": policies}
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ParameterError(f"episodes = {episodes!r}: expected a whole number >= 1")
    duration = env.unwrapped.batch.horizon * env.unwrapped.batch.period
    off_policy = LawPolicy(env, "none")
    rows = []
    for e in range(episodes):
        off = run_episode(env, off_policy, seed=seed + e)
        off_raw = {"status": off["status"], **{k: off[k] for k in RAW_KEYS}}
        for name, policy in policies.items():
            r = run_episode(env, policy, seed=seed + e)
            raw = {"status": r["status"], **{k: r[k] for k in RAW_KEYS}}
            ratios = normalise(raw, off_raw, duration)
            row = {"policy": name, "episode": e, "load_n": r["load_n"], "target_deg": r["target_deg"],
                   "stiffness_nm_per_deg": r["stiffness_nm_per_deg"], "return": r["return"], "status": r["status"],
                   **{k: r[k] for k in RAW_KEYS}, **{k: ratios[k] for k in NORMALISED_KEYS}}
            rows.append(row)
    return rows


def summarise(rows: list[dict]) -> list[dict]:
    """Means over episodes per policy of :func:`evaluate`'s rows (NaN-aware)."""
    out = []
    for name in dict.fromkeys(r["policy"] for r in rows):
        mine = [r for r in rows if r["policy"] == name]
        keys = [k for k, v in mine[0].items() if isinstance(v, float)]
        row = {"policy": name, "episodes": len(mine)}
        for k in keys:
            values = [r[k] for r in mine if isinstance(r[k], float) and math.isfinite(r[k])]
            row[k] = float(np.mean(values)) if values else math.nan
        out.append(row)
    return out
