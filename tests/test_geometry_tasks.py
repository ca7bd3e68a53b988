"""Geometry and task definitions: values against closed forms, Jacobians against finite differences."""

import math

import pytest
import torch

from stess_torch.geometry import (
    Box,
    Cylinder,
    Line,
    Plane,
    Sphere,
    primitive_from_dict,
    primitive_to_dict,
    quaternion_to_matrix,
)
from stess_torch.robot import Robot
from stess_torch.tasks import (
    AxisAlignment,
    AxisPointsAtLine,
    FirstOrder,
    JointLimitDynamics,
    JointPositions,
    PointBetweenPlanes,
    PointCoordinates,
    PointOnCylinder,
    PointOnPlane,
    PointOutsideSphere,
    PointPosition,
    PolicyDynamics,
    SphereClearance,
    Task,
    VelocityBounds,
)

torch.manual_seed(0)


@pytest.fixture(scope="module")
def robot():
    return Robot.load("yumi_right")


def random_q(robot, B, gen):
    u = torch.rand(B, robot.n_dof, generator=gen, dtype=torch.float64)
    # Stay off the limits so finite differences never cross them.
    return robot.q_lower + (0.1 + 0.8 * u) * (robot.q_upper - robot.q_lower)


# --- geometry ---------------------------------------------------------------------------------

def test_box_signed_distance_closed_form():
    box = Box([1.0, 0.0, 0.0], [0.5, 0.2, 0.1])
    x = torch.tensor([[2.0, 0.0, 0.0],    # 0.5 outside the +x face
                      [1.0, 0.0, 0.0],    # center: 0.1 inside (nearest face z)
                      [2.0, 1.2, 0.0]],   # outside an edge: hypot(0.5, 1.0)
                     dtype=torch.float64)
    d = box.signed_distance(x)
    assert d.tolist() == pytest.approx([0.5, -0.1, math.hypot(0.5, 1.0)])


def test_rotated_box_distance_and_gradient_match_finite_differences():
    R = quaternion_to_matrix([0.2, -0.3, 0.4, 0.8])
    box = Box([0.3, -0.2, 0.5], [0.15, 0.1, 0.02], R)
    gen = torch.Generator().manual_seed(1)
    x = box.center + 0.4 * (torch.rand(200, 3, generator=gen, dtype=torch.float64) - 0.5)
    g = box.distance_gradient(x)
    h = 1e-6
    fd = torch.stack([(box.signed_distance(x + h * e) - box.signed_distance(x - h * e)) / (2 * h)
                      for e in torch.eye(3, dtype=torch.float64)], dim=-1)
    # Away from the medial surfaces (where the SDF has kinks) the gradient is exact.
    smooth = (fd.norm(dim=-1) - 1).abs() < 1e-6
    assert smooth.sum() > 150
    assert torch.allclose(g[smooth], fd[smooth], atol=1e-5)
    assert torch.allclose(g.norm(dim=-1), torch.ones(200, dtype=torch.float64))


def test_sphere_cylinder_plane_line_distances():
    x = torch.tensor([[0.0, 3.0, 4.0]], dtype=torch.float64)
    assert Sphere([0, 0, 0], 1.0).signed_distance(x).item() == pytest.approx(4.0)
    assert Cylinder([0, 0, 0], [0, 0, 1], 1.0).signed_distance(x).item() == pytest.approx(2.0)
    assert Plane([0, 0, 2], 1.0).signed_distance(x).item() == pytest.approx(3.0)
    assert Line([0, 0, 0], [1, 0, 0]).distance(x).item() == pytest.approx(5.0)


def test_scene_dict_round_trip():
    box = Box([0.4, -0.2, 0.3], [0.15, 0.15, 0.005], quaternion_to_matrix([0, 0, 0.3826834, 0.9238795]))
    back = primitive_from_dict(primitive_to_dict("plate", box))
    assert torch.allclose(back.rotation, box.rotation, atol=1e-7)
    assert torch.allclose(back.half_extents, box.half_extents)
    with pytest.raises(ValueError, match="plate"):
        primitive_from_dict({"name": "plate", "type": "box", "position": [0, 0, 0]})
    with pytest.raises(ValueError, match="torus"):
        primitive_from_dict({"name": "x", "type": "torus"})


def test_bad_primitives_name_the_field():
    with pytest.raises(ValueError, match="Box.half_extents"):
        Box([0, 0, 0], [0.1, -0.1, 0.1])
    with pytest.raises(ValueError, match="Line.direction"):
        Line([0, 0, 0], [0, 0, 0])
    with pytest.raises(ValueError, match="Sphere.center"):
        Sphere([0, 0], 0.1)


# --- task Jacobians against finite differences of e(q) -----------------------------------------

def definitions(robot):
    plate = Box([0.45, -0.25, 0.3], [0.15, 0.15, 0.005], quaternion_to_matrix([0.1, 0.0, 0.0, 0.995]))
    cyl = Cylinder([0.45, -0.1, 0.0], [0, 0, 1], 0.15)
    return {
        "reach": PointPosition([0.45, -0.25, 0.2]),
        "coords": PointCoordinates([[1.0, 0, 0], [0, 0.6, 0.8]]),
        "plane": PointOnPlane(Plane([0.1, 0.2, 1.0], 0.3), side="above"),
        "between": PointBetweenPlanes([0, 0, 1], 0.2, 0.4),
        "cylinder": PointOnCylinder(cyl, "on"),
        "sphere": PointOutsideSphere(Sphere([0.4, -0.3, 0.3], 0.05), margin=0.01),
        "clearance": SphereClearance.for_robot(robot, {"plate": plate, "floor": Plane([0, 0, 1], 0.0)}, margin=0.02),
        "align": AxisAlignment(robot.ee_link, [0, 0, 1], [0, 0, -1]),
        "point_at": AxisPointsAtLine(robot.ee_link, [1, 0, 0], cyl.line),
        "joints": JointPositions.for_robot(robot),
        "link_point": PointPosition([0.3, -0.2, 0.5], link=robot.link_names[4], point=[0.01, 0.02, 0.03]),
    }


FD_TASKS = ["reach", "coords", "plane", "between", "cylinder", "sphere", "clearance", "align", "point_at",
            "joints", "link_point"]


@pytest.mark.parametrize("name", FD_TASKS)
def test_task_jacobian_matches_finite_differences(robot, name):
    task = definitions(robot)[name]
    gen = torch.Generator().manual_seed(sum(map(ord, name)))
    q = random_q(robot, 6, gen)
    rows = task.compute(robot.kinematics(q))
    assert rows.J.shape == (6, task.dim, robot.n_dof)
    h = 1e-6
    cols = []
    for j in range(robot.n_dof):
        dq = torch.zeros_like(q)
        dq[:, j] = h
        ep, em = task.compute(robot.kinematics(q + dq)).e, task.compute(robot.kinematics(q - dq)).e
        cols.append((ep - em) / (2 * h))
    fd = torch.stack(cols, dim=-1)
    assert torch.allclose(rows.J, fd, atol=1e-6), (rows.J - fd).abs().max()


def test_closest_clearance_rows_are_the_smallest(robot):
    plate = Box([0.45, -0.25, 0.3], [0.15, 0.15, 0.005])
    full = SphereClearance.for_robot(robot, [plate])
    few = SphereClearance.for_robot(robot, [plate], n_closest=3)
    kin = robot.kinematics(random_q(robot, 4, torch.Generator().manual_seed(3)))
    rf, rk = full.compute(kin), few.compute(kin)
    expected = rf.e.sort(dim=1).values[:, :3]
    assert torch.allclose(rk.e.sort(dim=1).values, expected)
    # each selected row's Jacobian is the full task's row with that value
    for b in range(4):
        for i in range(3):
            k = (rf.e[b] == rk.e[b, i]).nonzero()[0, 0]
            assert torch.allclose(rk.J[b, i], rf.J[b, k])


def test_sphere_clearance_errors(robot):
    with pytest.raises(ValueError, match="no collision spheres"):
        SphereClearance([Plane([0, 0, 1], 0.0)], [])
    with pytest.raises(ValueError, match="n_closest"):
        SphereClearance.for_robot(robot, [Plane([0, 0, 1], 0.0)], n_closest=10_000)
    # an unbatched kinematics on the torch rows: said so, not misread as 3 spheres of 21 (the C++ rows
    # read it as B = 1)
    torch_robot = Robot.load("yumi_right").use_kinematics("torch")
    with pytest.raises(ValueError, match=r"needs a batched kinematics.*\(B, 7\); got sphere centres of shape"):
        task = SphereClearance.for_robot(torch_robot, [Plane([0, 0, 1], 0.0)])
        task.compute(torch_robot.kinematics(torch_robot.q_home))


# --- dynamics ----------------------------------------------------------------------------------

def test_first_order_bounds_are_exponential_convergence(robot):
    kin = robot.kinematics(robot.q_home.unsqueeze(0))
    rows = PointPosition([0.45, -0.25, 0.2]).compute(kin)
    lo, hi = FirstOrder(2.0)(rows, kin)
    assert torch.equal(lo, hi) and torch.allclose(lo, -2.0 * rows.e)
    rows = PointOnPlane(Plane([0, 0, 1], 0.0), side="above").compute(kin)
    lo, hi = FirstOrder(3.0)(rows, kin)
    assert torch.allclose(lo, -3.0 * rows.e) and torch.isinf(hi).all()


def test_joint_limit_dynamics_stay_ordered_far_beyond_a_limit(robot):
    dyn = JointLimitDynamics(gain=10.0, velocity_limit=robot.qd_max)
    q = robot.q_home.clone().unsqueeze(0)
    q[0, 0] = robot.q_upper[0] + 1.0  # one radian past the limit: position law asks −10 rad/s
    kin = robot.kinematics(q)
    lo, hi = dyn(JointPositions.for_robot(robot).compute(kin), kin)
    assert (lo <= hi).all()
    assert hi[0, 0].item() == pytest.approx(-robot.qd_max[0].item())
    assert (lo >= -robot.qd_max - 1e-12).all() and (hi <= robot.qd_max + 1e-12).all()


def test_velocity_bounds(robot):
    kin = robot.kinematics(robot.q_home.unsqueeze(0))
    lo, hi = VelocityBounds(robot.qd_max)(JointPositions.for_robot(robot).compute(kin), kin)
    assert torch.allclose(hi[0], robot.qd_max) and torch.allclose(lo[0], -robot.qd_max)


def test_policy_dynamics_checks_shape_and_nan(robot):
    kin = robot.kinematics(robot.q_home.unsqueeze(0))
    task = Task("move", PointCoordinates(), PolicyDynamics(lambda x: 0.1 * x, lambda k: k.ee_position()))
    rows, lo, hi = task.compute(kin)
    assert torch.allclose(lo, 0.1 * kin.ee_position()) and torch.equal(lo, hi)
    task.dynamics.set_policy(lambda x: x[:, :2])
    with pytest.raises(ValueError, match="shape"):
        task.compute(kin)
    task.dynamics.set_policy(lambda x: x * float("nan"))
    with pytest.raises(ValueError, match="NaN"):
        task.compute(kin)
