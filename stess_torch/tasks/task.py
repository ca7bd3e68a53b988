"""Task: a definition (what is measured) driven by a dynamics (how fast it should change)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

from ..errors import InputError
from .base import TaskDefinition
from .dynamics import TaskDynamics
from .rows import TaskRows

if TYPE_CHECKING:   # annotations only: the robot module needs none of these
    from ..robot import Kinematics


@dataclass
class Task:
    name: str
    definition: TaskDefinition
    dynamics: TaskDynamics

    def compute(self, kin: Kinematics) -> tuple[TaskRows, torch.Tensor, torch.Tensor]:
        """Rows of this task at ``kin`` and the bounds on J q̇ they ask for."""
        try:
            rows = self.definition.compute(kin)
        except InputError as e:   # a definition's own shapes: say which task gave them (same error type)
            raise type(e)(f"task {self.name!r} ({type(self.definition).__name__}): {e}") from e
        if not isinstance(rows, TaskRows):
            raise InputError(f"task {self.name!r}: {type(self.definition).__name__}.compute returned a "
                             f"{type(rows).__name__}, expected TaskRows(e (B,m), J (B,m,n), e_lower, e_upper)")
        lower, upper = self.dynamics(rows, kin)
        if lower.shape != rows.e.shape or upper.shape != rows.e.shape:
            raise InputError(f"task {self.name!r}: dynamics bounds {tuple(lower.shape)}/{tuple(upper.shape)} "
                             f"do not match e {tuple(rows.e.shape)}")
        return rows, lower, upper
