"""Joint tasks: the joint positions kept inside their limits."""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from .._constants import constant, derived
from ..errors import InputError
from .base import TaskDefinition, Vector
from .rows import TaskRows

if TYPE_CHECKING:   # annotations only: the robot module needs none of these
    from ..robot import Kinematics, Robot


class JointPositions(TaskDefinition):
    """Joint limits: e = q, J = I, wanted in [q_lower + margin, q_upper − margin]."""

    def __init__(self, q_lower: Vector, q_upper: Vector, margin: float = 0.0) -> None:
        self.q_lower = torch.as_tensor(q_lower, dtype=torch.float64).reshape(1, -1) + margin
        self.q_upper = torch.as_tensor(q_upper, dtype=torch.float64).reshape(1, -1) - margin
        if (self.q_lower > self.q_upper).any():
            raise InputError(f"JointPositions: margin {margin} leaves an empty joint range")
        self.dim = self.q_lower.shape[1]

    @classmethod
    def for_robot(cls, robot: Robot, margin: float = 0.0) -> JointPositions:
        return cls(robot.q_lower, robot.q_upper, margin)

    def compute(self, kin: Kinematics) -> TaskRows:
        q = kin.q
        B, n = q.shape
        if n != self.dim:
            raise InputError(f"JointPositions: limits for {self.dim} joints but q has {n}")
        # The identity Jacobian (expanded to B) and the limits in q's dtype are constants: built once.
        J = constant(("eye", n, B), q, lambda dtype, device: torch.eye(n, dtype=dtype, device=device).expand(B, n, n))
        lo, hi, both = self._limits(q)
        return TaskRows(q, J, lo, hi, both)

    def _limits(self, like: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """(q_lower, q_upper, both stacked (2,1,n)) in like's dtype and device, built again only when
        the limits are replaced or changed in place."""
        def make():
            both = torch.stack([self.q_lower.to(like), self.q_upper.to(like)])
            return both[0], both[1], both

        return derived(self, "_limits_cache", (self.q_lower, self.q_upper), like, make)
