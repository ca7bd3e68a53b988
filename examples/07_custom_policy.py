"""Your own network as the policy: an nn.Module through the trial runner, interrupted, resumed and replayed.

    python examples/07_custom_policy.py [--trials 2] [--rollouts 40] [--out outputs/custom_policy]

A policy builder ``(cfg_policy, setup, seed)`` returns a ``stess_torch.Policy`` or, as here, any
``nn.Module`` from (B, d) states to (B, D) task velocities (wrapped in ``stess_torch.ModulePolicy``).
Register it under a name and select it with ``policy.name``: summary.json, the checkpoints and
policy.pt record that name, and resuming or replaying the run rebuilds the policy from it, so
register it in every process that does (a builder defined at module level also reaches the
worker processes of ``workers=N``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from omegaconf import OmegaConf
from torch import nn

import stess_torch as st
from stess_torch.cli.replay import load_run, replay_reach
from stess_torch.runs.config import compose_config
from stess_torch.runs.run import run_experiment
from stess_torch.runs.runner import TrialRunner


class TinyNet(nn.Module):
    """A residual two-layer network whose output layer starts at zero: no motion before learning."""

    def __init__(self, in_dim: int, out_dim: int, hidden: int, seed: int):
        super().__init__()
        with torch.random.fork_rng(devices=[]):   # seeded per trial, the global RNG left as it was
            torch.manual_seed(seed)
            self.inner = nn.Linear(in_dim, hidden, dtype=torch.float64)
        self.skip = nn.Linear(in_dim, out_dim, bias=False, dtype=torch.float64)
        self.out = nn.Linear(hidden, out_dim, dtype=torch.float64)
        for p in (self.out.weight, self.out.bias, self.skip.weight):
            nn.init.zeros_(p)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(torch.tanh(self.inner(x))) + self.skip(x)


def build_tiny_net(cfg_policy, setup, seed: int) -> nn.Module:
    return TinyNet(setup.kernel_centers.shape[1], setup.out_dim, int(cfg_policy.hidden), seed)


class StopAfter:
    """A progress hook that stops the run after ``n`` roll-outs, as Ctrl-C or a kill would."""

    def __init__(self, n: int):
        self.left = n

    def update(self, k: int = 1) -> None:
        self.left -= k
        if self.left <= 0:
            raise KeyboardInterrupt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--rollouts", type=int, default=40)
    ap.add_argument("--out", type=Path, default=Path("outputs/custom_policy"))
    args = ap.parse_args()

    st.register_policy("tiny_net", build_tiny_net)
    cfg = compose_config(["exp=reach2d_plane", "sim=kinematic", "solver=daqp", f"trials={args.trials}",
                          f"exp.rollouts={args.rollouts}", "workers=1", "progress=false"])
    cfg.policy = OmegaConf.create({"name": "tiny_net", "hidden": 16})

    runner = TrialRunner(cfg, args.out)   # a first session, stopped half way after PoWER's initial roll-outs
    first = int(cfg.exp.n_initial)
    try:
        runner.run(progress=StopAfter(args.trials * (first + max(1, (args.rollouts - first) // 2))))
    except KeyboardInterrupt:
        print(f"interrupted: checkpoint written {(args.out / 'checkpoint.pt').exists()}")
    finally:
        runner.close()
    summary = run_experiment(cfg, args.out, resume=True)   # the same run, continued from its checkpoint
    for i, t in enumerate(summary["trials"]):
        print(f"trial {i}: final distance {t['final_distance']:.3f} m, smallest clearance "
              f"{t['min_clearance'] * 1000:.1f} mm, collided {t['collided']}, roll-outs {t['rollouts']}")
    print(f"policy in summary.json: {summary['policy']}")

    cfg_run, saved = load_run(args.out / "trial_00")   # the run's own config.yaml and policy.pt
    replayed = replay_reach(args.out / "trial_00", cfg_run, saved, frames_n=3)   # PyBullet, noise free
    print(f"replayed final distance: {replayed['final_distance']:.3f} m")


if __name__ == "__main__":
    main()
