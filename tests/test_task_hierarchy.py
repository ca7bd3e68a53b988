"""TaskHierarchy: one call from q to q̇, strict priority, and safety tasks that cannot be met are reported."""

import pytest
import torch

from stess_torch.geometry import Plane
from stess_torch.hierarchy import Level, SafetyViolation, TaskHierarchy, solve_cascade
from stess_torch.robot import Robot
from stess_torch.tasks import FirstOrder, JointLimitDynamics, JointPositions, PointOnPlane, PointPosition, Task


@pytest.fixture(scope="module")
def robot():
    return Robot.load("yumi_right")


def conflicting(robot, strict=False):
    p0 = robot.kinematics(robot.q_home.unsqueeze(0)).ee_position()[0]
    z = p0[2].item()
    # Level 2 wants the point 10 cm below a plane that level 1 holds it above: it cannot be met.
    return TaskHierarchy(robot, [
        Task("above", PointOnPlane(Plane([0, 0, 1], z - 0.01), "above"), FirstOrder(5.0)),
        Task("below", PointOnPlane(Plane([0, 0, 1], z - 0.11), "below"), FirstOrder(5.0)),
        Task("reach", PointPosition(p0), FirstOrder(1.0)),
    ], strict=strict)


def test_unmeetable_safety_task_is_reported_and_raised_in_strict_mode(robot):
    step = conflicting(robot).step(robot.q_home)
    assert set(step.violations) == {"below"}
    assert step.violations["below"].item() > 0.1  # 5/s · 0.1 m of wanted velocity is left unmet
    with pytest.raises(SafetyViolation, match="below"):
        conflicting(robot, strict=True).step(robot.q_home)


def test_hierarchy_equals_the_cascade_of_its_rows(robot):
    h = TaskHierarchy(robot, [
        Task("joints", JointPositions.for_robot(robot, 0.05), JointLimitDynamics(5.0, robot.qd_max)),
        Task("reach", PointPosition([0.45, -0.25, 0.2]), FirstOrder(2.0)),
    ])
    q = robot.q_home.unsqueeze(0).repeat(3, 1) + 0.1 * torch.randn(3, robot.n_dof, dtype=torch.float64,
                                                                    generator=torch.Generator().manual_seed(0))
    step = h.step(q)
    kin = robot.kinematics(q)
    levels = []
    for lvl in h.levels:
        rows, lo, hi = lvl[0].compute(kin)
        levels.append(Level(rows.J, lo, hi))
    ref = solve_cascade(levels, solver="daqp")
    assert torch.allclose(step.qdot, ref.qdot, atol=1e-6)
    assert step.qdot.shape == (3, robot.n_dof)
    assert h(robot.q_home).shape == (robot.n_dof,)  # unbatched in, unbatched out


def test_bad_hierarchies_name_the_culprit(robot):
    reach = Task("reach", PointPosition([0.4, -0.2, 0.3]), FirstOrder(1.0))
    with pytest.raises(ValueError, match="reach"):
        TaskHierarchy(robot, [reach, reach])
    with pytest.raises(ValueError, match="safety_levels"):
        TaskHierarchy(robot, [reach], safety_levels=[3])
    with pytest.raises(KeyError, match="nothere"):
        TaskHierarchy(robot, [reach]).task("nothere")


def test_inconsistent_bounds_name_the_task(robot):
    from stess_torch.tasks import TaskDynamics

    class Backwards(TaskDynamics):  # a broken dynamics: lower above upper
        def __call__(self, rows, kin):
            return rows.e * 0 + 1.0, rows.e * 0

    h = TaskHierarchy(robot, [Task("broken_reach", PointPosition([0.4, -0.2, 0.3]), Backwards())])
    with pytest.raises(ValueError, match="broken_reach"):
        h.step(robot.q_home)


def test_step_reuses_a_kinematics_of_the_same_q_and_refuses_another(robot):
    h = TaskHierarchy(robot, [
        Task("joints", JointPositions.for_robot(robot, 0.05), JointLimitDynamics(5.0, robot.qd_max)),
        Task("reach", PointPosition([0.45, -0.25, 0.2]), FirstOrder(2.0)),
    ], solver="daqp")
    q = robot.q_home.unsqueeze(0) + 0.05
    own = h.step(q).qdot
    h.solver.reset()   # both steps cold: a warm start would move the last bits
    assert torch.equal(h.step(q, kin=robot.kinematics(q)).qdot, own)
    with pytest.raises(ValueError, match="another q"):
        h.step(q, kin=robot.kinematics(q + 1e-9))
    with pytest.raises(ValueError, match="another q"):
        h.step(q, kin=robot.kinematics(q[0]))   # unbatched: not the pass the step would run


def test_a_definition_or_dynamics_that_lacks_its_method_is_refused_when_made():
    from stess_torch.tasks import TaskDefinition, TaskDynamics

    class NoRows(TaskDefinition):   # forgot compute
        dim = 1

    class NoBounds(TaskDynamics):   # forgot __call__
        pass

    for cls in (NoRows, NoBounds):
        with pytest.raises(TypeError, match="abstract"):
            cls()
