"""Task dynamics: how fast a task function should change.

A dynamics turns ``TaskRows`` into bounds on J q̇ for one hierarchy level:
``lower ≤ J q̇ ≤ upper``. Kept apart from the definitions (as HiQP does) so the
same measure can be driven by a fixed control law or by a learned policy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import torch

from ..errors import InputError
from .rows import TaskRows

if TYPE_CHECKING:   # annotations only: the robot module needs none of these
    from ..robot import Kinematics


class TaskDynamics:
    """Base class: ``dynamics(rows, kin) -> (lower, upper)``, each (B,m)."""

    def __call__(self, rows: TaskRows, kin: Kinematics) -> tuple[torch.Tensor, torch.Tensor]:  # pragma: no cover
        raise NotImplementedError


class FirstOrder(TaskDynamics):
    """ė* = −λ·(distance to the target interval): lower = λ(e_lower − e), upper = λ(e_upper − e).

    For an equality this is the paper's ė* = −λe; for "keep e ≥ 0" it is the
    inequality form ė ≥ −λe, which lets e approach its bound at most exponentially.
    """

    def __init__(self, gain: float):
        if not gain > 0:
            raise InputError(f"FirstOrder.gain must be positive, got {gain}")
        self.gain = float(gain)

    def __call__(self, rows: TaskRows, kin: Kinematics):
        return self.gain * (rows.e_lower - rows.e), self.gain * (rows.e_upper - rows.e)


class VelocityBounds(TaskDynamics):
    """Bounds on the task velocity itself: −limit ≤ J q̇ ≤ limit (joint velocity limits with J = I)."""

    def __init__(self, limit):
        self.limit = torch.as_tensor(limit, dtype=torch.float64).reshape(1, -1)
        if not (self.limit > 0).all():
            raise InputError(f"VelocityBounds.limit must be positive, got {self.limit.tolist()}")

    def __call__(self, rows: TaskRows, kin: Kinematics):
        lim = self.limit.to(rows.e).expand_as(rows.e)
        return -lim, lim


class JointLimitDynamics(TaskDynamics):
    """Joint limits with velocity limits: λ(q_min − q) ≤ q̇ ≤ λ(q_max − q), intersected with ±q̇_max.

    If the arm stands so far beyond a limit that the two sets do not meet, the
    velocity limit wins (the joint returns at full speed): the bounds stay ordered.
    """

    def __init__(self, gain: float, velocity_limit):
        self.position = FirstOrder(gain)
        self.velocity = VelocityBounds(velocity_limit)

    def __call__(self, rows: TaskRows, kin: Kinematics):
        pl, pu = self.position(rows, kin)
        vl, vu = self.velocity(rows, kin)
        lower = torch.minimum(torch.maximum(pl, vl), vu)
        upper = torch.maximum(torch.minimum(pu, vu), vl)
        return lower, upper


class PolicyDynamics(TaskDynamics):
    """The policy slot: ė* = policy(x) with x = state_fn(kin), an equality on every row.

    ``policy`` is any callable (B,d_in) -> (B,m), an ``nn.Module`` or an
    exploration wrapper around one; swap it with ``set_policy``.
    """

    def __init__(self, policy: Callable[[torch.Tensor], torch.Tensor], state_fn: Callable):
        self.policy = policy
        self.state_fn = state_fn

    def set_policy(self, policy: Callable[[torch.Tensor], torch.Tensor]) -> None:
        self.policy = policy

    def __call__(self, rows: TaskRows, kin: Kinematics):
        out = self.policy(self.state_fn(kin))
        if out.shape != rows.e.shape:
            raise InputError(f"PolicyDynamics: policy output has shape {tuple(out.shape)}, "
                             f"the task expects {tuple(rows.e.shape)}")
        if not torch.isfinite(out).all():
            raise InputError("PolicyDynamics: the policy returned NaN/inf; refusing to command the arm with it")
        out = out.to(rows.e)
        return out, out
