"""Task definitions: what a task measures.

A definition maps the robot's kinematics to ``TaskRows``: the task function
e(q) (B,m), its Jacobian J = ∂e/∂q (B,m,n) and the interval [e_lower, e_upper]
that e should lie in. How fast e should move there is the job of a dynamics
(``tasks.dynamics``), as in HiQP.

Point tasks act on a point fixed on a link; ``link=None`` means the robot's
end-effector point (``ee_link`` + ``tcp_offset``). The definitions live one
concept a module: ``point``, ``axis``, ``clearance``, ``joints`` and ``self_collision``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch

from .._constants import constant
from ..errors import InputError
from .rows import TaskRows

if TYPE_CHECKING:   # annotations only: the robot module needs none of these
    from ..robot import Kinematics

INF = math.inf
Vector = Sequence[float] | torch.Tensor   # a point, direction or list of bounds, as numbers or a tensor


class TaskDefinition(ABC):
    """Base class: subclasses implement ``compute(kin) -> TaskRows`` and set ``dim``, its number of rows."""

    dim: int

    @abstractmethod
    def compute(self, kin: Kinematics) -> TaskRows:
        """The rows of this task at the kinematics' configurations."""


def _interval(like: torch.Tensor, lower: float, upper: float, m: int
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(lo (1,m), hi (1,m), both (2,1,m)): a task's target interval, ``TaskRows``' last three arguments.

    Constant: built once per (bounds, m, dtype, device) and shared by every step (_constants.py).
    """
    def make(dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        both = torch.empty((2, 1, m), dtype=dtype, device=device)
        both[0].fill_(lower)
        both[1].fill_(upper)
        return both[0], both[1], both

    # float.hex keeps 0.0 and -0.0 apart (they are equal as keys)
    return constant(("interval", float(lower).hex(), float(upper).hex(), m), like, make)


def vector3(value: Vector, what: str) -> torch.Tensor:
    """``value`` as a (3,) float64 tensor of finite numbers; an InputError naming ``what`` (e.g.
    ``PointPosition.target``) at construction, rather than a reshape error at the first step."""
    try:
        t = torch.as_tensor(value, dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError) as e:
        raise InputError(f"{what} must be 3 numbers (x, y, z), got {value!r} ({e})") from None
    if t.numel() != 3 or t.dim() > 2 or (t.dim() == 2 and 1 not in t.shape):
        raise InputError(f"{what} must have shape (3,) (x, y, z), got {tuple(t.shape)}: {t.tolist()}")
    t = t.reshape(3)
    if not torch.isfinite(t).all():
        raise InputError(f"{what} must be finite, got {t.tolist()}")
    return t


class _PointTask(TaskDefinition):
    """Shared: the position and Jacobian of the task's point."""

    def __init__(self, link: str | None = None, point: Vector | None = None) -> None:
        self.link = link
        self.point = None if point is None else vector3(point, f"{type(self).__name__}.point")

    def _point(self, kin: Kinematics) -> tuple[torch.Tensor, torch.Tensor]:
        if self.link is None:
            return kin.ee_position(), kin.ee_jacobian()
        return kin.position(self.link, self.point), kin.point_jacobian(self.link, self.point)
