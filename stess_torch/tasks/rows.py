"""TaskRows: what a task definition measures at one configuration."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..errors import InputError


@dataclass
class TaskRows:
    """Task function values, Jacobian and the set the task wants e to lie in.

    e (B,m), J (B,m,n) with ė = J q̇, and the target interval [e_lower, e_upper]
    (B,m): equal bounds for an equality, an infinite bound for a one-sided row.

    ``interval`` (optional): the same two bounds stacked, (2,1,m) or (2,B,m), as the
    task definitions give them; a dynamics may then treat both bounds in one op
    (``FirstOrder``). Whoever gives it keeps it equal to [e_lower; e_upper].
    """

    e: torch.Tensor
    J: torch.Tensor
    e_lower: torch.Tensor
    e_upper: torch.Tensor
    interval: torch.Tensor | None = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        if not isinstance(self.e, torch.Tensor) or self.e.dim() != 2:
            got = tuple(self.e.shape) if isinstance(self.e, torch.Tensor) else type(self.e).__name__
            raise InputError(f"TaskRows: e must have shape (B, m) (batch, rows; one row: (B, 1)), got {got}")
        B, m = self.e.shape
        if self.J.shape[:2] != (B, m):
            raise InputError(f"TaskRows: J has shape {tuple(self.J.shape)}, expected ({B}, {m}, n)")
        # expand only where it changes the shape (B > 1): at B = 1 the (1,m) bounds are kept as they are
        if self.e_lower.shape != (B, m):
            self.e_lower = self.e_lower.expand(B, m)
        if self.e_upper.shape != (B, m):
            self.e_upper = self.e_upper.expand(B, m)

    @property
    def m(self) -> int:
        return self.e.shape[1]

    def violation(self) -> torch.Tensor:
        """(B,m) distance of e outside its target interval (0 where satisfied)."""
        return (self.e_lower - self.e).clamp_min(0) + (self.e - self.e_upper).clamp_min(0)
