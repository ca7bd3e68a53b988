"""One learning trial's state and records (what the runner checkpoints and writes out)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..learners.base import Learner
from ..policies import Policy

__all__ = ["Trial"]


@dataclass
class Trial:
    """A trial: its policy and learner, its outcome flags and the records of its roll-outs."""

    index: int
    seed: int
    policy: Policy
    learner: Learner
    done: bool = False
    collided: bool = False
    converged: bool = False
    rollouts_to_converge: int | None = None
    min_clearance: float = float("inf")
    final_distance: float = float("nan")
    evaluated_updates: int = 0
    q: list = field(default_factory=list)
    ee: list = field(default_factory=list)
    returns: list = field(default_factory=list)
    collided_flags: list = field(default_factory=list)
    eval_q: list = field(default_factory=list)
    eval_returns: list = field(default_factory=list)   # (learning roll-outs so far, noise-free return)
    eval_distance: list = field(default_factory=list)
    safety_slack: float = 0.0
    nan_rollouts: int = 0           # roll-outs stopped because the policy gave a non-finite output
    first_nan_rollout: int | None = None   # learning roll-outs done before the first of them
    self_contact_rollouts: int | None = None   # roll-outs with an arm-arm contact; None: not counted

    def note_self_contacts(self, self_contacts, b: int) -> None:
        """Count roll-out b of a batch if the simulator saw the arm touch itself (when it looks)."""
        if self_contacts is not None:
            self.self_contact_rollouts = (self.self_contact_rollouts or 0) + int(int(self_contacts[b]) > 0)

    def note_nan(self, nan_step, b: int) -> None:
        """Count roll-out b of a batch if its policy output went non-finite."""
        if nan_step is not None and int(nan_step[b]) >= 0:
            self.nan_rollouts += 1
            if self.first_nan_rollout is None:
                self.first_nan_rollout = self.learner.n_rollouts
