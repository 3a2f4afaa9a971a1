"""Steps per second of the vectorised environment against the single one in a Python loop.

    python benchmarks/vector_env.py [--envs 1 16 256 1024] [--seconds 2] [--json]

Baseline, measured in the same run: ``pamarm/BrakeStep-v0`` made by ``gymnasium.make`` (with
Gymnasium's default wrappers: order enforcing, passive checker) stepped in a plain Python loop, one
control sample per step, with a constant brake command, and the same environment unwrapped. Then
``BrakeStepVectorEnv`` (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``) with
``--envs`` copies, each step advancing every copy one control sample in one compiled call. The
copies run the paper's case with NEXT_STEP autoreset, so the resets (every 6000 steps) are in the
figures. Each figure is the best of three timed windows of about ``--seconds`` each (after one
warm-up step, so the compile is not in them); the ratio is to the wrapped single environment.
Prints the figures and the load average, writes nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import gymnasium as gym
import numpy as np

import pamarm.envs  # noqa: F401 (registers the environments)


def _rate(step, per_call: int, seconds: float) -> float:
    """Environment steps per second of ``step`` (``per_call`` steps a call): best of three windows."""
    step()
    best = 0.0
    for _ in range(3):
        calls, start = 0, time.perf_counter()
        while True:
            for _ in range(50):
                step()
            calls += 50
            elapsed = time.perf_counter() - start
            if elapsed >= seconds / 3:
                break
        best = max(best, calls * per_call / elapsed)
    return best


def single(wrapped: bool, seconds: float) -> float:
    env = gym.make("pamarm/BrakeStep-v0")
    if not wrapped:
        env = env.unwrapped
    env.reset(seed=0)
    action = np.array([0.2], dtype=np.float32)
    state = {"done": False}

    def step():
        if state["done"]:
            env.reset()
        _, _, terminated, truncated, _ = env.step(action)
        state["done"] = terminated or truncated

    return _rate(step, 1, seconds)


def vector(n: int, seconds: float) -> float:
    envs = gym.make_vec("pamarm/BrakeStep-v0", num_envs=n, vectorization_mode="vector_entry_point")
    envs.reset(seed=0)
    actions = np.full((n, 1), 0.2, dtype=np.float32)
    return _rate(lambda: envs.step(actions), n, seconds)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, nargs="+", default=[1, 16, 256, 1024], help="copies of the vectorised env")
    ap.add_argument("--seconds", type=float, default=2.0, help="time of each measurement [s]")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    out = {"single_wrapped_steps_per_s": single(True, args.seconds),
           "single_unwrapped_steps_per_s": single(False, args.seconds)}
    for n in args.envs:
        out[f"vector_{n}_steps_per_s"] = vector(n, args.seconds)
        out[f"vector_{n}_ratio"] = out[f"vector_{n}_steps_per_s"] / out["single_wrapped_steps_per_s"]
    out["load_average"] = os.getloadavg()[0]
    out["cores"] = os.cpu_count()
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:32s} {v:14.1f}" if isinstance(v, float) else f"{k:32s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
