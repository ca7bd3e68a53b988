"""Closed loop: an avoidance task above a reach task keeps a point on its side of a plane.

Level 1 holds the end-effector above a plane (ė ≥ −λe); level 2 pulls it towards
targets that lie below the plane. Integrating q ← q + q̇·dt for 10,000 control steps,
the point may go below the plane only by the discretisation error of the
first-order law: e_{k+1} ≥ (1 − λ·dt)·e_k up to O(dt²·‖q̇‖²) curvature terms,
which for these gains stays under TOLERANCE.
"""

import math

import torch

from stess_torch.geometry import Plane
from stess_torch.hierarchy.task_hierarchy import TaskHierarchy
from stess_torch.robot import Robot
from stess_torch.tasks import FirstOrder, JointLimitDynamics, JointPositions, PointOnPlane, PointPosition, Task

TOLERANCE = 1e-4  # metres below the plane that discretisation may cost
STEPS = 10_000
DT = 0.01


def test_avoidance_holds_while_reach_pulls_through_the_plane():
    robot = Robot.load("yumi_right")
    q = robot.q_home.clone().unsqueeze(0)
    p0 = robot.kinematics(q).ee_position()[0]
    plane = Plane([0.0, 0.0, 1.0], p0[2].item() - 0.05)
    reach = PointPosition(p0 - torch.tensor([0.0, 0.0, 0.2], dtype=torch.float64))
    hierarchy = TaskHierarchy(robot, [
        Task("joint_limits", JointPositions.for_robot(robot, margin=0.02), JointLimitDynamics(5.0, robot.qd_max)),
        Task("above_plane", PointOnPlane(plane, side="above"), FirstOrder(5.0)),
        Task("reach", reach, FirstOrder(2.0)),
    ])
    lowest, closest = math.inf, math.inf
    for k in range(STEPS):
        # The target circles 20 cm below the start, so the reach keeps pulling through the plane.
        angle = 2 * math.pi * k / 2000
        reach.target = p0 + torch.tensor([0.08 * math.cos(angle), 0.08 * math.sin(angle), -0.2], dtype=torch.float64)
        step = hierarchy.step(q)
        assert torch.isfinite(step.qdot).all()
        q = q + DT * step.qdot
        e = plane.signed_distance(robot.kinematics(q).ee_position()).item()
        lowest = min(lowest, e)
        closest = min(closest, (robot.kinematics(q).ee_position()[0] - reach.target).norm().item())
    assert lowest >= -TOLERANCE, f"the point went {-lowest:.2e} m below the plane"
    # The reach did pull the point onto the plane (the constraint was active, not idle).
    assert lowest < 1e-3
    # And it stays within the joint limits throughout.
    assert (q >= robot.q_lower - 1e-6).all() and (q <= robot.q_upper + 1e-6).all()
