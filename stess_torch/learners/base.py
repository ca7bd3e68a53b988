"""The learner protocol: what the trial runner asks of any policy-search learner.

One trial = one policy + one learner. Every lockstep iteration the runner

1. asks ``learner.propose(n)`` for the roll-outs to run now (``n`` from
   ``learner.n_proposals(per_iteration)``, capped by the roll-outs left);
2. rolls them out, with every other live trial's, in one batch through the
   cascade and the simulator. A :class:`Proposal` with ``noise`` explores the
   policy's time-invariant way (``Policy.explore``); a learner with
   ``differentiable = True`` is rolled out through its policy module itself,
   with gradients (KinematicSim), and its :meth:`Learner.loss` is
   back-propagated once for the whole batch;
3. hands each roll-out back, as an :class:`Outcome`, to ``learner.update``.

The runner also evaluates the noise-free θ after every update (unless a
proposal already ``evaluates`` it), decides convergence, checkpoints
``state_dict()`` and logs ``scalars()``. A learner therefore only says what to
try and what to make of the result.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch

from ..policies.base import Policy

__all__ = ["Proposal", "Outcome", "Learner"]


@dataclass
class Proposal:
    """One roll-out a learner asks for.

    base: (P,) the policy parameters to run; noise: (P,) exploration added the
    policy's way (RBF: on the most active kernel only), or None; evaluates: the
    roll-out is noise-free at the current θ, so it is also the trial's
    evaluation; token: the learner's own handle, given back in ``update``.
    """

    base: torch.Tensor
    noise: torch.Tensor | None = None
    evaluates: bool = False
    token: object = None


@dataclass
class Outcome:
    """What one roll-out gave, as the runner hands it back to ``Learner.update``.

    returns_to_go: (T,) Q_t; episode_return: R, the ranked return;
    most_active: (T,) the active parameter group per step; final_distance: d
    of the convergence test; success: d met the test; collided: the roll-out
    touched an obstacle; last: the trial ends with this roll-out (no update
    is needed).
    """

    returns_to_go: torch.Tensor
    episode_return: float
    most_active: torch.Tensor
    final_distance: float
    success: bool
    collided: bool
    last: bool = False


class Learner(ABC):
    """Base class of the learners the trial runner drives (PoWER, GradientLearner, CEM, yours).

    Subclasses set ``name``, ``policy`` and the counters ``n_rollouts`` (roll-outs
    told so far) and ``n_updates`` (updates of θ so far), and implement
    :meth:`propose`, :meth:`update`, :meth:`state_dict` and :meth:`load_state_dict`.
    """

    name: str = "?"
    differentiable: bool = False   # needs roll-outs with gradients (KinematicSim) and defines ``loss``
    policy: Policy
    n_updates: int
    if TYPE_CHECKING:
        # Read-only to the runner: an attribute (CEM) or a property (PoWER) may provide it. Declared
        # for the type checker only, so that a subclass's ``self.n_rollouts = 0`` still just works.
        @property
        def n_rollouts(self) -> int: ...

    @property
    def theta(self) -> torch.Tensor:
        """(P,) the current noise-free parameters (what an evaluation roll-out runs)."""
        return self.policy.get_flat()

    def n_proposals(self, per_iteration: int) -> int:
        """How many roll-outs to ask for in the next iteration (the runner caps it by the roll-outs left)."""
        return per_iteration

    @abstractmethod
    def propose(self, n: int) -> list[Proposal]:
        """The next ``n`` roll-outs to run (fewer only if the learner must see results first; never 0 for n ≥ 1)."""

    @abstractmethod
    def update(self, proposal: Proposal, outcome: Outcome) -> bool:
        """Take one finished roll-out into account; returns True when θ (and the policy) changed."""

    def loss(self, R: torch.Tensor) -> torch.Tensor:
        """Differentiable learners: the loss of returns R (k,) with graph, summed into one backward pass."""
        raise NotImplementedError(f"{type(self).__name__} is not differentiable")

    def scalars(self) -> dict[str, float]:
        """Numbers worth a TensorBoard curve after each update (e.g. PoWER's β)."""
        return {}

    @abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly (tensors, numbers, lists: loadable with weights_only=True)."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a ``state_dict``."""
