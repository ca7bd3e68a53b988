"""Task library: definitions (e, J, target interval) and dynamics (bounds on ė)."""

from .axis import AxisAlignment, AxisAlongDirection, AxisPointsAtLine, AxisRadialToLine
from .base import TaskDefinition
from .clearance import PointOutsideSphere, SphereClearance
from .dynamics import FirstOrder, JointLimitDynamics, PolicyDynamics, TaskDynamics, VelocityBounds
from .joints import JointPositions
from .point import (
    CylinderTangentCoordinates,
    PointBetweenPlanes,
    PointCoordinates,
    PointOnCylinder,
    PointOnPlane,
    PointPosition,
)
from .rows import TaskRows
from .safety import clearance_task, joint_limit_task, safety_tasks, self_clearance_task
from .self_collision import SelfClearance, self_collision_pairs
from .task import Task

__all__ = [
    "AxisAlignment", "AxisAlongDirection", "AxisPointsAtLine", "AxisRadialToLine",
    "CylinderTangentCoordinates", "JointPositions", "PointBetweenPlanes", "PointCoordinates",
    "PointOnCylinder", "PointOnPlane", "PointOutsideSphere", "PointPosition", "SphereClearance",
    "TaskDefinition", "FirstOrder", "JointLimitDynamics", "PolicyDynamics", "TaskDynamics",
    "VelocityBounds", "TaskRows", "Task", "joint_limit_task", "clearance_task", "safety_tasks",
    "SelfClearance", "self_collision_pairs", "self_clearance_task",
]
