"""What the safe-exploration methods share: the command q̇_cmd, the constraint rows, a step's answer.

The command is what the hierarchy's movement level asks for with nothing above it: the
action (ė*, policy coordinates) mapped through the end-effector Jacobian by the damped
pseudo-inverse, i.e. a one-level cascade of the movement task (with the plane projection
beside it in Exp 3, as in the unconstrained env). The constraints are the hierarchy's own
safety tasks (joint limits, self-clearance, clearance: the same ``Task`` objects), read at the
same configuration: ``lower ≤ J q̇ ≤ upper`` (the intervals hierarchy/level.py receives) for the
QP filter, the position-level rows ``e_lower ≤ e(q) ≤ e_upper`` for ATACOM.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import torch

from ..errors import InputError
from ..hierarchy.task_hierarchy import TaskHierarchy
from ..tasks import Task

if TYPE_CHECKING:
    from ..robot import Kinematics

__all__ = ["LayerStep", "ConstraintRows", "constraint_rows", "METHODS", "check_method"]

#: The values of ``safety=``: the action layer over the same scene (envs/reach.py).
METHODS = ("stess", "none", "penalty", "lagrangian", "qp_filter", "atacom")


def check_method(method: str) -> str:
    if method not in METHODS:
        raise InputError(f"safety={method!r}: one of {list(METHODS)}")
    return method


@dataclass
class LayerStep:
    """One step of an action layer: q̇ (B,n), slacks of rows it could not meet (name -> (B,)),
    and the method's own per-arm info fields (name -> (B,) array)."""

    qdot: torch.Tensor
    violations: dict[str, torch.Tensor] = field(default_factory=dict)
    info: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass
class ConstraintRows:
    """The safety tasks' rows at one configuration, stacked over the tasks.

    A (B,m,n), lower/upper (B,m): bounds on A q̇ (the tasks' dynamics); e, e_lower, e_upper
    (B,m): the task values and the interval they must stay in; names: the task of each row.
    """

    A: torch.Tensor
    lower: torch.Tensor
    upper: torch.Tensor
    e: torch.Tensor
    e_lower: torch.Tensor
    e_upper: torch.Tensor
    names: list[str]


def constraint_rows(tasks: Sequence[Task], kin: Kinematics) -> ConstraintRows:
    """The rows of ``tasks`` at ``kin``, each task's J, bounds and interval (Task.compute)."""
    if not tasks:
        raise InputError("constraint_rows: no safety task to constrain the action with")
    parts = [t.compute(kin) for t in tasks]
    B = kin.q.shape[0]
    names = [t.name for t, (r, _, _) in zip(tasks, parts, strict=True) for _ in range(r.m)]

    def cat(ts: list[torch.Tensor]) -> torch.Tensor:
        return torch.cat([t.expand(B, -1) for t in ts], dim=1).to(torch.float64)

    return ConstraintRows(torch.cat([r.J for r, _, _ in parts], dim=1).to(torch.float64),
                          cat([lo for _, lo, _ in parts]), cat([hi for _, _, hi in parts]),
                          cat([r.e for r, _, _ in parts]), cat([r.e_lower for r, _, _ in parts]),
                          cat([r.e_upper for r, _, _ in parts]), names)


class CommandLayer:
    """Base of the filters: q̇_cmd from ``command`` (a one-level hierarchy holding the policy slot),
    the constraint rows from ``tasks``. Subclasses turn (q̇_cmd, rows) into the q̇ sent to the arm."""

    def __init__(self, command: TaskHierarchy, tasks: Sequence[Task]) -> None:
        if len(command.levels) != 1:
            raise InputError(f"{type(self).__name__}: the command must be one level (the movement), "
                             f"got {len(command.levels)} levels")
        self.command = command
        self.tasks = list(tasks)
        self.solver = command.solver   # the env resets and forgets its warm starts as the hierarchy's

    def command_qdot(self, q: torch.Tensor, kin: Kinematics) -> torch.Tensor:
        return self.command.step(q, kin=kin).qdot

    def step(self, q: torch.Tensor, kin: Kinematics | None = None) -> LayerStep:
        q2 = q.unsqueeze(0) if q.ndim == 1 else q
        with torch.inference_mode():
            if kin is None:
                kin = self.command.robot.kinematics(q2)
            qdot_cmd = self.command_qdot(q2, kin)
            rows = constraint_rows(self.tasks, kin)
            out = self.filter(qdot_cmd, rows, kin)
        return out

    def filter(self, qdot_cmd: torch.Tensor, rows: ConstraintRows, kin: Kinematics) -> LayerStep:
        raise NotImplementedError
