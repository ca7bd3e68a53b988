"""Your own learner through the trial runner: a (1+λ) hill climber on Exp 3, with workers, logs and summary.json.

    python examples/06_custom_learner.py [--trials 2] [--rollouts 60] [--out outputs/hill_climb]

A learner implements ``stess_torch.learners.Learner``: ``propose`` says which
parameters to roll out, ``update`` takes each result. The runner does the rest
(batched safe roll-outs, evaluations of θ, convergence, checkpoints,
TensorBoard, the run directory). Register a builder under a name and select it
with ``learner.name``.
"""

from __future__ import annotations

import argparse

import torch
from omegaconf import OmegaConf

from stess_torch.learners import Learner, Outcome, Proposal
from stess_torch.runs.config import compose_config
from stess_torch.runs.factories import register_learner
from stess_torch.runs.run import run_experiment


class HillClimb(Learner):
    """Draw λ perturbations θ + σε of the whole vector; move to the best if it beats the current return."""

    name = "hill_climb"

    def __init__(self, policy, sigma: float, lam: int, seed: int):
        self.policy, self.sigma, self.lam = policy, float(sigma), int(lam)
        self.generator = torch.Generator().manual_seed(seed)
        self.best_return = -float("inf")
        self.batch: list[tuple[float, torch.Tensor]] = []
        self.n_rollouts = self.n_updates = 0

    def n_proposals(self, per_iteration: int) -> int:
        return self.lam

    def propose(self, n: int) -> list[Proposal]:
        theta = self.policy.get_flat()
        eps = torch.randn(n, theta.numel(), generator=self.generator, dtype=theta.dtype)
        self.batch, self.expected = [], n
        return [Proposal(theta + self.sigma * e) for e in eps]

    def update(self, proposal: Proposal, outcome: Outcome) -> bool:
        self.n_rollouts += 1
        self.batch.append((outcome.episode_return, proposal.base))
        if len(self.batch) < self.expected:
            return False
        R, theta = max(self.batch, key=lambda item: item[0])
        if R <= self.best_return:
            return False
        self.best_return = R
        self.policy.set_flat(theta)
        self.n_updates += 1
        return True

    def scalars(self) -> dict[str, float]:
        return {"best_return": self.best_return}

    def state_dict(self) -> dict:
        return {"theta": self.policy.get_flat(), "best": self.best_return, "rng": self.generator.get_state(),
                "n": [self.n_rollouts, self.n_updates]}

    def load_state_dict(self, state: dict) -> None:
        self.policy.set_flat(state["theta"])
        self.best_return, (self.n_rollouts, self.n_updates) = state["best"], state["n"]
        self.generator.set_state(state["rng"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=2)
    ap.add_argument("--rollouts", type=int, default=60)
    ap.add_argument("--out", default="outputs/hill_climb")
    args = ap.parse_args()

    register_learner("hill_climb", lambda cl, exp, policy, seed, cp: HillClimb(policy, cl.sigma, cl.lam, seed))
    cfg = compose_config(["exp=reach2d_plane", "sim=kinematic", f"trials={args.trials}",
                          f"exp.rollouts={args.rollouts}", "workers=1", "progress=false"])
    cfg.learner = OmegaConf.create({"name": "hill_climb", "sigma": 0.3, "lam": 10})
    summary = run_experiment(cfg, args.out)
    for i, t in enumerate(summary["trials"]):
        print(f"trial {i}: final distance {t['final_distance']:.3f} m, smallest clearance "
              f"{t['min_clearance'] * 1000:.1f} mm, collided {t['collided']}, converged {t['converged']}")
    print(f"collision trials {summary['collision_trials']}, converged {summary['converged_trials']}/{args.trials}; "
          f"run directory {args.out}")


if __name__ == "__main__":
    main()
