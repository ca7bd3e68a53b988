"""An analytic policy gradient: θ follows the gradient of the roll-out return itself.

The return of a roll-out is a differentiable function of θ: the policy's
output ė* goes through the cascade (hierarchy/differentiable.py), the
integration of ``KinematicSim`` and the robot's kinematics into the final
end-effector position and every q̇ of eq. 8. So instead of estimating the
gradient from perturbed roll-outs (PoWER), back-propagate through one (or a
batch of M, e.g. over random contexts) and take an optimizer step.

Usage::

    learner = GradientLearner(policy, lr=0.01)
    loss = -returns.mean()              # returns (M,) from a differentiable roll-out of `policy`
    learner.step(loss, episodes=M)      # backward, clip, optimizer step; counts M roll-outs

Counting: ``n_rollouts`` counts simulated episodes (a batch of M per step
counts M), so that roll-outs to converge compare fairly with PoWER's.
"""

from __future__ import annotations

import math
from typing import Any

import torch

from ..errors import InputError
from ..policies.base import Policy
from .base import Learner, Outcome, Proposal

__all__ = ["OPTIMIZERS", "OBJECTIVES", "GradientLearner"]

OBJECTIVES = ("return", "log_return")   # loss −R, or −log R
OPTIMIZERS = {"adam": torch.optim.Adam, "sgd": torch.optim.SGD, "adamw": torch.optim.AdamW,
              "rmsprop": torch.optim.RMSprop}


class GradientLearner(Learner):
    """Trains any ``Policy`` (an ``nn.Module``) with a PyTorch optimizer on a differentiable loss.

    lr: learning rate, multiplied by ``lr_decay`` after every update; optimizer: a
    name in ``OPTIMIZERS``; grad_clip: largest global gradient norm (None: no
    clipping); weight_decay: passed to the optimizer; objective: the loss of a
    return R, "return" (−R) or "log_return" (−log R).
    Every trainable parameter of the policy is trained, so an ``RBFPolicy`` with
    ``learn_centers``/``learn_widths`` moves its kernels too.
    """

    name = "gradient"
    differentiable = True
    n_rollouts: int

    def __init__(self, policy: Policy, lr: float = 1e-2, optimizer: str = "adam", grad_clip: float | None = 1.0,
                 weight_decay: float = 0.0, seed: int = 0, lr_decay: float = 1.0, objective: str = "return") -> None:
        if optimizer not in OPTIMIZERS:
            raise InputError(f"learner.optimizer must be one of {sorted(OPTIMIZERS)}, got {optimizer!r}")
        if objective not in OBJECTIVES:
            raise InputError(f"learner.objective must be one of {OBJECTIVES}, got {objective!r}")
        self.objective = objective
        if not (math.isfinite(lr) and lr > 0):
            raise InputError(f"learner.lr must be a finite number > 0, got {lr}")
        if grad_clip is not None and not grad_clip > 0:
            raise InputError(f"learner.grad_clip must be > 0 or None, got {grad_clip}")
        self.policy = policy
        self.params = [p for p in policy.parameters() if p.requires_grad]
        if not self.params:
            raise InputError(f"{type(policy).__name__} has no trainable parameters")
        self.optimizer = OPTIMIZERS[optimizer](self.params, lr=float(lr), weight_decay=float(weight_decay))
        if not 0 < lr_decay <= 1:
            raise InputError(f"learner.lr_decay must be in (0, 1], got {lr_decay}")
        # lr ← lr·lr_decay after every update (1: constant), so a policy can settle in its basin.
        self.scheduler = torch.optim.lr_scheduler.ExponentialLR(self.optimizer, gamma=float(lr_decay))
        self.grad_clip = grad_clip
        self.seed = int(seed)
        self.n_rollouts = 0
        self.n_updates = 0
        self.last_grad_norm = float("nan")
        self.history: list[float] = []     # the loss of every step

    @property
    def theta(self) -> torch.Tensor:
        """(P,) the policy's current flat parameters."""
        return self.policy.get_flat()

    @property
    def beta(self) -> float:       # no exploration noise: kept for logging parity with PoWER
        return 0.0

    # ------------------------------------------------------- the runner's protocol
    def propose(self, n: int) -> list[Proposal]:
        """One noise-free roll-out of the current θ: the gradient comes from it, and it is the evaluation too."""
        return [Proposal(self.theta, None, evaluates=True)]

    def loss(self, R: torch.Tensor) -> torch.Tensor:
        if self.objective == "return":
            return -R
        return -torch.log(R.clamp_min(1e-300))

    def update(self, proposal: Proposal, outcome: Outcome) -> bool:
        """The optimizer step on the gradients the runner's backward pass left (none after the last roll-out)."""
        before = self.n_updates
        self.step(None, episodes=1, update=not outcome.last)
        return self.n_updates > before

    def scalars(self) -> dict[str, float]:
        return {"grad_norm": self.last_grad_norm}

    def count(self, episodes: int) -> None:
        """Count roll-outs that were simulated but not (yet) used for a step."""
        self.n_rollouts += int(episodes)

    def step(self, loss: torch.Tensor | None, episodes: int, update: bool = True) -> float:
        """Back-propagate ``loss`` (unless None: gradients already accumulated), clip, step.

        ``episodes`` roll-outs are counted; with ``update=False`` only the
        gradients are cleared (e.g. a converged trial stops here). Returns the
        gradient norm before clipping.
        """
        if loss is not None:
            if not loss.requires_grad:
                raise InputError("GradientLearner.step: loss has no gradient (was the roll-out differentiable?)")
            loss.backward()
            self.history.append(float(loss.detach()))
        self.count(episodes)
        grads = [p.grad for p in self.params if p.grad is not None]
        norm = float(torch.linalg.vector_norm(torch.stack([g.norm() for g in grads]))) if grads else 0.0
        self.last_grad_norm = norm
        if update and grads and math.isfinite(norm):
            if self.grad_clip is not None:
                torch.nn.utils.clip_grad_norm_(self.params, self.grad_clip)
            self.optimizer.step()
            self.scheduler.step()
            self.n_updates += 1
        self.optimizer.zero_grad(set_to_none=True)
        return norm

    def state_dict(self) -> dict[str, Any]:
        return {"optimizer": self.optimizer.state_dict(), "scheduler": self.scheduler.state_dict(),
                "n_rollouts": self.n_rollouts, "n_updates": self.n_updates, "history": list(self.history)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.n_rollouts = int(state["n_rollouts"])
        self.n_updates = int(state["n_updates"])
        self.history = list(state["history"])
