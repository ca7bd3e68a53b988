"""Task library: definitions (e, J, target interval) and dynamics (bounds on ė)."""

from .definitions import (
    AxisAlignment,
    AxisAlongDirection,
    AxisPointsAtLine,
    AxisRadialToLine,
    CylinderTangentCoordinates,
    JointPositions,
    PointBetweenPlanes,
    PointCoordinates,
    PointOnCylinder,
    PointOnPlane,
    PointOutsideSphere,
    PointPosition,
    SphereClearance,
    TaskDefinition,
)
from .dynamics import FirstOrder, JointLimitDynamics, PolicyDynamics, TaskDynamics, VelocityBounds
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
