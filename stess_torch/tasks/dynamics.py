"""Task dynamics: how fast a task function should change.

A dynamics turns ``TaskRows`` into bounds on J q̇ for one hierarchy level:
``lower ≤ J q̇ ≤ upper``. Kept apart from the definitions (as HiQP does) so the
same measure can be driven by a fixed control law or by a learned policy.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import torch

from .._constants import derived
from ..errors import InputError
from .rows import TaskRows

if TYPE_CHECKING:   # annotations only: the robot module needs none of these
    from ..robot import Kinematics


def _all_finite(t: torch.Tensor) -> bool:
    """Whether every entry of t is finite: in NumPy for a CPU tensor (one call instead of three torch ops)."""
    if t.device.type == "cpu" and t.dtype in (torch.float64, torch.float32):
        return bool(np.isfinite(t.detach().numpy()).all())
    return bool(torch.isfinite(t).all())


class TaskDynamics(ABC):
    """Base class: ``dynamics(rows, kin) -> (lower, upper)``, each (B,m)."""

    @abstractmethod
    def __call__(self, rows: TaskRows, kin: Kinematics) -> tuple[torch.Tensor, torch.Tensor]:
        """Bounds (lower, upper) on ė of the rows."""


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
        both = rows.interval
        # Both bounds in one sub and one mul (elementwise: the same values). Not where autograd records:
        # the backward would sum the two halves' gradients in one reduction instead of two adds.
        if both is not None and not (rows.e.requires_grad and torch.is_grad_enabled()):
            d = self.gain * (both - rows.e)
            return d[0], d[1]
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

    def _bounds(self, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, bool]:
        """(−limit, limit, whether −limit < limit everywhere) in like's dtype and device, built again
        only when ``limit`` is replaced or changed in place."""
        def make():
            pos = self.limit.to(like)
            neg = -pos
            return neg, pos, bool((neg < pos).all())

        return derived(self, "_bounds_cache", (self.limit,), like, make)


class JointLimitDynamics(TaskDynamics):
    """Joint limits with velocity limits: λ(q_min − q) ≤ q̇ ≤ λ(q_max − q), intersected with ±q̇_max.

    If the arm stands so far beyond a limit that the two sets do not meet, the
    velocity limit wins (the joint returns at full speed): the bounds stay ordered.
    """

    def __init__(self, gain: float, velocity_limit):
        self.position = FirstOrder(gain)
        self.velocity = VelocityBounds(velocity_limit)

    def __call__(self, rows: TaskRows, kin: Kinematics):
        both = rows.interval
        if (both is not None and type(self.position) is FirstOrder and type(self.velocity) is VelocityBounds
                and not (rows.e.requires_grad and torch.is_grad_enabled())):
            # One sub, one mul and one clamp for both bounds: clamp(p, vl, vu) = min(max(p, vl), vu) is
            # the lower bound below, and for vl < vu (limit > 0) equals max(min(p, vu), vl), the upper
            # one; min and max pick one of their inputs (NaN propagates in both), so the values are the
            # same. Not under autograd: maximum's backward halves the gradient at a tie, clamp's does not.
            vl, vu, ordered = self.velocity._bounds(rows.e)
            if ordered:
                b = torch.clamp(self.position.gain * (both - rows.e), vl, vu)
                return b[0], b[1]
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
        if not _all_finite(out):
            raise InputError("PolicyDynamics: the policy returned NaN/inf; refusing to command the arm with it")
        out = out.to(rows.e)
        return out, out
