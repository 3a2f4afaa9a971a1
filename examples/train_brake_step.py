"""Train a small brake policy on ``pamarm/BrakeStep-v0`` with Stable-Baselines3, then score it
against the paper's energy law and the other brake laws with the metrics of ``pamarm compare``.

    pip install -e ".[rl]"            # Stable-Baselines3 and PyTorch
    python examples/train_brake_step.py --steps 100000 --out runs/sac

The policy acts every 10 control samples (10 ms) over 2 s episodes whose load, target and joint
stiffness are drawn around the paper's case; the reward is −(ΔJ_v + ΔJ_e) per action (see
docs/envs.md). SAC, because the action is continuous; a few minutes per 10^5 steps on one core.
The scores are the mean over ``--episodes`` evaluation episodes (the same scenarios for every
policy) of J_v, J_e and settling, raw and as ratios to the brake off on each scenario.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import pamarm.envs  # noqa: F401 (registers the environments)
from pamarm.envs.policies import LawPolicy, evaluate, summarise

SCENARIOS = {"load_n": (0.0, 12.0), "target_deg": (40.0, 75.0), "stiffness_nm_per_deg": (0.08, 0.15)}
ENV_ARGS = {"scenarios": SCENARIOS, "duration": 2.0, "act_every": 10}
LAWS = ("energy", "skyhook", "clipped", "none")
SHOWN = ("speed_integral_rad", "difference_area_rad_s", "settling_time_s", "jv_ratio", "je_ratio", "return")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000, help="training steps (actions)")
    ap.add_argument("--episodes", type=int, default=10, help="evaluation episodes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("runs/sac"), help="folder for the model and the scores")
    args = ap.parse_args(argv)
    try:
        from stable_baselines3 import SAC
        from stable_baselines3.common.monitor import Monitor
    except ImportError:
        raise SystemExit("this example needs Stable-Baselines3: pip install -e '.[rl]'") from None

    env = Monitor(gym.make("pamarm/BrakeStep-v0", **ENV_ARGS))
    model = SAC("MlpPolicy", env, seed=args.seed, verbose=1, learning_starts=2_000,
                policy_kwargs={"net_arch": [64, 64]})
    model.learn(total_timesteps=args.steps, progress_bar=False)
    args.out.mkdir(parents=True, exist_ok=True)
    model.save(args.out / "brake_step_sac")

    scoring = gym.make("pamarm/BrakeStep-v0", **ENV_ARGS)
    policies = {"sac": lambda obs: model.predict(obs, deterministic=True)[0]}
    policies.update({law: LawPolicy(scoring, law) for law in LAWS})
    rows = evaluate(scoring, policies, episodes=args.episodes, seed=10_000 + args.seed)
    summary = summarise(rows)
    (args.out / "scores.json").write_text(json.dumps({"episodes": rows, "summary": summary}, indent=1))
    print(f"{'policy':10s}" + "".join(f"{k:>24s}" for k in SHOWN))
    for row in summary:
        print(f"{row['policy']:10s}" + "".join(f"{row[k]:24.4f}" for k in SHOWN))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
