"""A Gymnasium environment whose every step runs the safe cascade, driven by random actions.

    python examples/05_gym_env.py [--episodes 3] [--steps 200] [--env stess_torch/ReachAvoid-v0]

The action is the lowest level's command ė* (here the hand's 3-D velocity,
bounded by ±0.5 m/s); the levels above it (joint limits, 1 cm arm-plate
clearance) hold whatever the action is, so any RL library explores inside the
safe space. Random actions are the worst explorer there is: the script prints
each episode's return, its smallest clearance and whether it collided, and the
largest safety slack seen. `--steps` cuts an episode short (its horizon is 2 s, 200 steps).
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import stess_torch.envs  # noqa: F401  (importing it registers the stess_torch/* environments)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", default="stess_torch/ReachAvoid-v0")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--steps", type=int, default=200, help="at most this many steps per episode")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    env = gym.make(args.env)
    env.action_space.seed(args.seed)
    smallest, worst_slack = float("inf"), 0.0
    for episode in range(args.episodes):
        env.reset(seed=args.seed + episode)
        ret, clearance, collided = 0.0, float("inf"), False
        for _ in range(args.steps):
            _, reward, terminated, truncated, info = env.step(env.action_space.sample())
            ret += reward
            clearance = min(clearance, info["min_clearance"])
            collided |= info["collided"]
            worst_slack = max(worst_slack, info["safety_slack"])
            if terminated or truncated:
                break
        smallest = min(smallest, clearance)
        print(f"episode {episode}: return {ret:.4f}, smallest clearance {clearance:.4f} m, collided {collided}")
    env.close()
    print(f"smallest clearance over all episodes: {smallest:.4f} m (margin 0.0100 m)")
    print(f"largest safety slack: {worst_slack:.2e}")


if __name__ == "__main__":
    main()
