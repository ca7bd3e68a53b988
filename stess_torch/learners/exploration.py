"""One PoWER roll-out's exploration: the parameters it started from, its noise draw, and the steps it recorded."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..errors import InputError
from ..policies.base import Policy, TensorLike

__all__ = ["Exploration"]


@dataclass
class Exploration:
    """One roll-out's exploration: the parameters it started from and its noise draw.

    base: (P,) θ_j, the learner's parameters at ``ask`` time; noise: (P,) E_j;
    beta: the β it was drawn with; index: the roll-out's number (ask order).
    """

    base: torch.Tensor
    noise: torch.Tensor
    beta: float = 1.0
    index: int = 0
    _active: list[int] = field(default_factory=list, repr=False)

    @property
    def params(self) -> torch.Tensor:
        """(P,) θ_j + E_j, the absolute perturbed parameters (what the update stores)."""
        return self.base + self.noise

    @property
    def most_active(self) -> torch.Tensor:
        """(T,) long: the active group (RBF: most active kernel) at each recorded step."""
        return torch.tensor(self._active, dtype=torch.long)

    @property
    def n_steps(self) -> int:
        return len(self._active)

    def clear(self) -> None:
        """Forget the recorded steps (to replay the same noise from the start)."""
        self._active.clear()

    def act(self, policy: Policy, x: TensorLike, record: bool = True) -> torch.Tensor:
        """y(x; θ_j + ε_{j,t}) for states x (B, d_in) or (d_in,).

        With ``record`` (the default) x must be one state, (d_in,) or (1, d_in):
        one call is one step, and its active group is appended to ``most_active``.
        Use ``record=False`` to evaluate the perturbed policy on a batch.
        """
        P = self.base.numel()
        if policy.n_params != P:
            raise InputError(f"policy has {policy.n_params} parameters, this exploration has {P}")
        xb, single = policy._check_input(x)
        if record and xb.shape[0] != 1:
            raise InputError(
                f"act(record=True) takes one state per step, shape ({policy.in_dim},) or (1, {policy.in_dim}); "
                f"got {tuple(xb.shape)}; pass record=False to evaluate a batch"
            )
        base = self.base.to(dtype=policy.dtype, device=policy.device)
        noise = self.noise.to(dtype=policy.dtype, device=policy.device)
        if policy.local_exploration:
            active = policy.active_group(xb)  # (B,)
            mask = policy.exploration_groups().unsqueeze(0) == active.unsqueeze(1)  # (B, P)
            theta = base + mask.to(noise.dtype) * noise
        else:
            active = torch.zeros(xb.shape[0], dtype=torch.long)
            theta = base + noise
        y = policy.forward_flat(xb, theta)
        if record:
            self._active.append(int(active[0]))
        return y[0] if single else y
