"""The usual safety levels of a skill: joint limits on top, then clearance to the scene's obstacles."""

from __future__ import annotations

from collections.abc import Mapping

from .clearance import SphereClearance
from .dynamics import FirstOrder, JointLimitDynamics
from .joints import JointPositions
from .self_collision import SelfClearance
from .task import Task

__all__ = ["joint_limit_task", "clearance_task", "self_clearance_task", "safety_tasks"]


def joint_limit_task(robot, margin: float = 0.05, gain: float = 5.0, name: str = "joint_limits") -> Task:
    """Joints ``margin`` (rad) inside the URDF limits and under their speed limits: λ(q_min − q) ≤ q̇ ≤ λ(q_max − q)."""
    return Task(name, JointPositions.for_robot(robot, margin=margin), JointLimitDynamics(gain, robot.qd_max))


def clearance_task(robot, obstacles: Mapping, margin: float = 0.01, gain: float = 5.0,
                   n_closest: int | None = None, name: str = "clearance") -> Task:
    """Every collision sphere of ``robot`` at least ``margin`` (m) from every obstacle (name -> primitive).

    ``n_closest``: keep only that many closest sphere–obstacle rows per step (None: all).
    """
    return Task(name, SphereClearance.for_robot(robot, obstacles, margin=margin, n_closest=n_closest),
                FirstOrder(gain))


def self_clearance_task(robot, margin: float = 0.01, gain: float = 5.0, n_closest: int | None = 24,
                        name: str = "self_clearance") -> Task:
    """The robot's sphere pairs that can meet (tasks/self_collision.py) at least ``margin`` (m) apart.

    ``n_closest``: rows kept per step (the closest pairs; None: all, some hundreds on a Panda).
    """
    return Task(name, SelfClearance.for_robot(robot, margin=margin, n_closest=n_closest), FirstOrder(gain))


def safety_tasks(robot, obstacles: Mapping | None = None, *, joint_margin: float = 0.05, joint_gain: float = 5.0,
                 clearance_margin: float = 0.01, clearance_gain: float = 5.0, clearance_rows: int | None = None,
                 clearance_name: str = "clearance", self_collision: bool = False,
                 self_margin: float = 0.01, self_rows: int | None = 24) -> list[Task]:
    """[joint limits, self-clearance, clearance]: the top levels of a safe hierarchy.

    The self-clearance only with ``self_collision=True``, the clearance only with
    obstacles. Each entry is one level; put your own levels (projections, the policy
    slot) after them.
    """
    tasks = [joint_limit_task(robot, joint_margin, joint_gain)]
    if self_collision:
        tasks.append(self_clearance_task(robot, self_margin, clearance_gain, self_rows))
    if obstacles:
        tasks.append(clearance_task(robot, obstacles, clearance_margin, clearance_gain, clearance_rows,
                                    name=clearance_name))
    return tasks
