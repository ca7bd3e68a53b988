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
        rows = self.definition.compute(kin)
        lower, upper = self.dynamics(rows, kin)
        if lower.shape != rows.e.shape or upper.shape != rows.e.shape:
            raise InputError(f"task {self.name!r}: dynamics bounds {tuple(lower.shape)}/{tuple(upper.shape)} "
                             f"do not match e {tuple(rows.e.shape)}")
        return rows, lower, upper
