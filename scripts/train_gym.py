"""Train a standard RL algorithm inside the safe space: python scripts/train_gym.py [--env ID] [--timesteps N]

Uses stable-baselines3 (SAC) if it is installed; otherwise prints that the
example is skipped and exits 0. The environment's step runs the cascade, so
every action the algorithm explores is filtered by the safety levels
(stess_torch/envs). Prints the success rate and the smallest clearance of a
few noise-free evaluation episodes.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="stess_torch/ReachAvoid-v0")
    ap.add_argument("--timesteps", type=int, default=20_000)
    ap.add_argument("--episodes", type=int, default=5, help="evaluation episodes")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="where to save the trained model (.zip)")
    args = ap.parse_args(argv)
    if importlib.util.find_spec("stable_baselines3") is None:
        print("stable-baselines3 is not installed: example skipped (pip install stable-baselines3 to run it)")
        return 0

    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import SAC

    import stess_torch.envs  # noqa: F401  (registers the environments)

    torch.set_num_threads(1)
    env = gym.make(args.env)
    model = SAC("MlpPolicy", env, seed=args.seed, verbose=0, learning_starts=min(1000, args.timesteps // 2))
    model.learn(total_timesteps=args.timesteps)
    successes, closest = 0, np.inf
    for ep in range(args.episodes):
        obs, _ = env.reset(seed=1000 + ep)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, term, trunc, info = env.step(action)
            closest = min(closest, info["min_clearance"])
            done = term or trunc
        successes += bool(info["is_success"])
    print(f"trained SAC on {args.env} for {args.timesteps} steps: success {successes}/{args.episodes}, "
          f"smallest clearance {closest * 1000:.1f} mm")
    if args.out:
        model.save(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
