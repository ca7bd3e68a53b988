"""The task of example 02 with an MLP policy instead of the RBF network: the one switch.

    python examples/03_mlp_policy.py [--rollouts 60] [--steps 100] [--seed 0]

Everything else (hierarchy, roll-out, reward, PoWER) is example 02's, imported
from it. A global policy has no "most active kernel", so PoWER perturbs every
parameter at every step and weighs whole episodes (its `weighting="auto"`
picks that from `policy.local_exploration`). The last layer starts at zero, so
θ₀ commands no motion, as the RBF's θ = 0 does. Prints the noise-free return
before and after learning and the smallest clearance over every roll-out.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import torch

import stess_torch as st

sys.path.insert(0, str(Path(__file__).resolve().parent))   # so the sibling example imports from anywhere
ex02 = importlib.import_module("02_power_rbf_custom_task")  # a name starting with a digit needs importlib


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rollouts", type=int, default=60, help="learning roll-outs (8 initial ones included)")
    ap.add_argument("--steps", type=int, default=100, help="control steps of 10 ms per roll-out")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    lower = torch.tensor([0.33, -0.35, 0.26], dtype=torch.float64)
    upper = torch.tensor([0.53, -0.17, 0.38], dtype=torch.float64)
    # Inputs scaled to about [-1, 1] over the same box the RBF kernels covered.
    policy = st.MLPPolicy(3, 3, hidden=(16, 16), input_shift=(lower + upper) / 2, input_scale=(upper - lower) / 2)
    # γ is per parameter; the MLP's noise acts at every step through all 387 of them, so it is smaller.
    ex02.report(ex02.train(policy, gamma=0.01, rollouts=args.rollouts, steps=args.steps, seed=args.seed))


if __name__ == "__main__":
    main()
