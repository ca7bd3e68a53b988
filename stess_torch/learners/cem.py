"""The cross-entropy method over a policy's flat parameters: a baseline learner, and the proof that
a learner is a plug-in (this file, ``conf/learner/cem.yaml`` and one line in the learner registry).

Each generation draws ``population`` parameter vectors θ_i ~ N(μ, diag σ²), rolls them
all out in one batch, and refits μ and σ to the ``n_elite`` best by episode return:

    μ ← mean of the elites,   σ ← std of the elites + ``std_floor``

(the floor keeps the search from collapsing onto one roll-out). Unlike PoWER,
the whole vector is perturbed at every step (no per-kernel exploration), and
no reward-to-go is needed. The runner evaluates μ after every generation.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from ..errors import InputError
from ..policies.base import Policy, TensorLike
from .base import Learner, Outcome, Proposal

__all__ = ["CEM"]


class CEM(Learner):
    """Diagonal-Gaussian cross-entropy method.

    policy: any ``Policy``; μ starts at its current parameters and every update is
    written back into it. init_std: σ at the start, a float or (P,) tensor.
    population: roll-outs per generation; n_elite: how many best refit μ, σ.
    std_floor: added to the refitted σ. seed: the learner's own generator.
    """

    name = "cem"
    n_rollouts: int

    def __init__(self, policy: Policy, init_std: TensorLike, population: int = 10, n_elite: int = 3,
                 std_floor: float = 0.01, seed: int = 0) -> None:
        if int(population) < 2:
            raise InputError(f"learner.population must be >= 2, got {population}")
        if not 1 <= int(n_elite) <= int(population):
            raise InputError(f"learner.n_elite must be in [1, population={population}], got {n_elite}")
        if not (math.isfinite(std_floor) and std_floor >= 0):
            raise InputError(f"learner.std_floor must be a finite number >= 0, got {std_floor}")
        self.policy = policy
        self.population, self.n_elite, self.std_floor = int(population), int(n_elite), float(std_floor)
        self.seed = int(seed)
        self._mean = policy.get_flat().detach().clone()
        P = self._mean.numel()
        std = torch.as_tensor(init_std, dtype=torch.float64).reshape(-1)
        if std.numel() not in (1, P) or not (torch.isfinite(std).all() and (std > 0).all()):
            raise InputError(f"learner init_std must be a positive float or ({P},) tensor, got {std.tolist()[:5]}")
        self._std = std.expand(P).clone().to(self._mean)
        self._generator = torch.Generator().manual_seed(self.seed)
        self._pending = 0                     # proposals of the current generation not yet told
        self._generation: list[tuple[float, torch.Tensor]] = []   # (return, θ_i) told so far
        self.history: list[float] = []
        self.n_rollouts = 0
        self.n_updates = 0

    @property
    def theta(self) -> torch.Tensor:
        return self._mean.clone()

    def n_proposals(self, per_iteration: int) -> int:
        return self.population

    def propose(self, n: int) -> list[Proposal]:
        eps = torch.randn(n, self._mean.numel(), generator=self._generator, dtype=torch.float64).to(self._mean)
        self._pending = n
        self._generation = []
        return [Proposal(self._mean + self._std * e) for e in eps]

    def update(self, proposal: Proposal, outcome: Outcome) -> bool:
        R = float(outcome.episode_return)
        if not math.isfinite(R):
            raise InputError(f"CEM.update: episode_return must be finite, got {R}")
        self.history.append(R)
        self.n_rollouts += 1
        self._generation.append((R, proposal.base))
        if len(self._generation) < self._pending:
            return False
        # The whole generation is in: refit to its elites (a generation cut short by the roll-out
        # limit refits to what it has).
        ranked = sorted(self._generation, key=lambda item: -item[0])[: self.n_elite]
        elites = torch.stack([theta for _, theta in ranked])
        self._mean = elites.mean(0)
        spread = elites.std(0, unbiased=False) if len(ranked) > 1 else torch.zeros_like(self._mean)
        self._std = spread + self.std_floor
        self.policy.set_flat(self._mean)
        self._generation, self._pending = [], 0
        self.n_updates += 1
        return True

    def scalars(self) -> dict[str, float]:
        return {"mean_std": float(self._std.mean())}

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self._mean.clone(), "std": self._std.clone(), "rng_state": self._generator.get_state(),
                "history": torch.tensor(self.history, dtype=torch.float64), "n_rollouts": self.n_rollouts,
                "n_updates": self.n_updates, "pending": self._pending,
                "generation_returns": torch.tensor([r for r, _ in self._generation], dtype=torch.float64),
                "generation_params": (torch.stack([t for _, t in self._generation]) if self._generation
                                      else torch.zeros(0, self._mean.numel(), dtype=self._mean.dtype))}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state["mean"].numel() != self._mean.numel():
            raise InputError(f"CEM checkpoint has {state['mean'].numel()} parameters, this policy "
                             f"{self._mean.numel()}")
        self._mean, self._std = state["mean"].clone().to(self._mean), state["std"].clone().to(self._mean)
        self._generator.set_state(state["rng_state"].clone())
        self.history = [float(r) for r in state["history"].tolist()]
        self.n_rollouts, self.n_updates = int(state["n_rollouts"]), int(state["n_updates"])
        self._pending = int(state["pending"])
        # Both saved from the same generation list (an empty one as (0,) and (0, P)).
        self._generation = [(float(r), p.clone()) for r, p in zip(state["generation_returns"],
                                                                   state["generation_params"], strict=True)]
        self.policy.set_flat(self._mean)
