"""Gymnasium environments of the arm: ``pamarm/BrakeStep-v0`` and ``pamarm/MuscleArm-v0``.

Importing this package registers both (Gymnasium 1.x has no plugin entry points: import it, or name
it in the id, ``gymnasium.make("pamarm.envs:pamarm/BrakeStep-v0")``)::

    import gymnasium as gym
    import pamarm.envs
    env = gym.make("pamarm/BrakeStep-v0")                      # the paper's case
    envs = gym.make_vec("pamarm/BrakeStep-v0", num_envs=256, vectorization_mode="vector_entry_point")

The environments (:mod:`pamarm.envs.arm`), the vectorised one (:mod:`pamarm.envs.vector`) and the
brake laws as policies (:mod:`pamarm.envs.policies`) load the compiled code only when made.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

__all__ = ["ENV_IDS", "register_envs"]

#: id: (environment, vectorised environment)
ENV_IDS = {
    "pamarm/BrakeStep-v0": ("pamarm.envs.arm:BrakeStepEnv", "pamarm.envs.vector:BrakeStepVectorEnv"),
    "pamarm/MuscleArm-v0": ("pamarm.envs.arm:MuscleArmEnv", "pamarm.envs.vector:MuscleArmVectorEnv"),
}


def register_envs() -> None:
    """Register the environments with Gymnasium (once; importing the package does it)."""
    for env_id, (entry, vector_entry) in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry, vector_entry_point=vector_entry)


register_envs()
