"""SphereClearance's C++ rows (compiled_rows=True, robot/kinematics/_clearance.cpp) against the torch rows on the
known robots, against finite differences, on hand-placed degenerate points, in a hierarchy step, and
their input checks."""

from __future__ import annotations

import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("pinocchio", reason="the 'fast' extra (package pin) is not installed")

from stess_torch.errors import InputError  # noqa: E402
from stess_torch.geometry import Box, Cylinder, Plane, Sphere, axis_rotation  # noqa: E402
from stess_torch.robot import Robot  # noqa: E402
from stess_torch.robot.kinematics.compiled_kinematics import CompiledKinematics  # noqa: E402
from stess_torch.tasks.clearance import SphereClearance, _clearance_extension  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from conftest import assert_plate_reach_matches_torch, require_compiled_clearance  # noqa: E402

require_compiled_clearance()   # CI builds it (pip install -e .): there this module runs, or fails

ROBOTS = ("yumi_right", "panda", "iiwa")
TOL = 1e-12


@pytest.fixture(scope="module")
def robots():
    """name -> (torch robot: the reference path, compiled robot: Pinocchio frames and C++ rows)."""
    return {name: (Robot.load(name).use_kinematics("torch"),
                   Robot.load(name).use_kinematics("pinocchio", compiled_rows=True)) for name in ROBOTS}


def seed_of(*parts) -> int:
    return zlib.crc32(repr(parts).encode()) % 1000   # str hashes vary between runs


def random_q(robot, B, seed):
    gen = torch.Generator().manual_seed(seed)
    return robot.q_lower + (robot.q_upper - robot.q_lower) * torch.rand(B, robot.n_dof, generator=gen,
                                                                         dtype=torch.float64)


def scenes(centers: torch.Tensor) -> dict[str, list]:
    """Obstacles placed among the arm's sphere centres (S,3): some spheres inside, others on each side.
    Placed off any centre, so that no centre lies on a box's medial surface or an axis."""
    S = len(centers)
    a, b = centers[S // 2], centers[S - 2]
    box = Box(a + torch.tensor([0.011, -0.007, 0.005], dtype=torch.float64), [0.12, 0.07, 0.045],
              axis_rotation("z", 35.0) @ axis_rotation("x", 20.0))
    sphere = Sphere(a + torch.tensor([0.02, 0.01, -0.015], dtype=torch.float64), 0.09)
    plane = Plane.through(a + torch.tensor([0.003, 0.002, -0.001], dtype=torch.float64), [0.3, -0.5, 0.8])
    cylinder = Cylinder(a + torch.tensor([0.013, -0.004, 0.0], dtype=torch.float64), [0.2, 0.9, -0.3], 0.06)
    box2 = Box(b + torch.tensor([-0.004, 0.009, 0.012], dtype=torch.float64), [0.05, 0.09, 0.03])
    return {"box": [box], "sphere": [sphere], "plane": [plane], "cylinder": [cylinder],
            "mixed": [box, sphere, plane, cylinder, box2]}


def sorted_rows(e, J):
    """Rows in ascending e, ties by row number: the compiled path's order with n_closest."""
    order = torch.from_numpy(np.lexsort((np.arange(e.shape[1])[None].repeat(len(e), 0), e.numpy()), axis=1))
    return e.gather(1, order), J.gather(1, order[..., None].expand(-1, -1, J.shape[-1]))


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("scene", ["box", "sphere", "plane", "cylinder", "mixed"])
@pytest.mark.parametrize("B", [1, 5, None])   # None: an unbatched q (n,)
def test_compiled_rows_equal_torch_rows(robots, name, scene, B):
    ref_robot, fast_robot = robots[name]
    q = random_q(ref_robot, B or 1, seed=seed_of(name, scene, B))
    obstacles = scenes(ref_robot.kinematics(q).sphere_centers()[0])[scene]
    ref_kin = ref_robot.kinematics(q)
    fast_kin = fast_robot.kinematics(q if B else q[0])
    assert type(fast_kin) is CompiledKinematics and fast_kin.compiled_rows
    total = len(ref_robot.collision_spheres) * len(obstacles)
    for k in (None, 6 if len(obstacles) == 1 else 12):
        task = SphereClearance.for_robot(ref_robot, obstacles, margin=0.01, n_closest=k)
        ref, fast = task.compute(ref_kin), task.compute(fast_kin)
        want = (B or 1, k or total)
        assert fast.e.shape == want and fast.J.shape == want + (ref_robot.n_dof,)
        assert fast.e.dtype == torch.float64 and fast.J.dtype == torch.float64
        e, J = (ref.e, ref.J) if k is None else sorted_rows(ref.e, ref.J)
        np.testing.assert_allclose(fast.e.numpy(), e.numpy(), atol=TOL, rtol=0, err_msg=f"e, n_closest={k}")
        np.testing.assert_allclose(fast.J.numpy(), J.numpy(), atol=TOL, rtol=0, err_msg=f"J, n_closest={k}")
        torch.testing.assert_close(fast.e_lower, ref.e_lower, rtol=0, atol=0)
        torch.testing.assert_close(fast.e_upper, ref.e_upper, rtol=0, atol=0)
        if k is not None:   # the k smallest of all rows, in their sorted order
            full = SphereClearance.for_robot(ref_robot, obstacles, n_closest=None).compute(ref_kin)
            e_all, J_all = sorted_rows(full.e, full.J)
            np.testing.assert_allclose(fast.e.numpy(), e_all[:, :k].numpy(), atol=TOL, rtol=0)
            np.testing.assert_allclose(fast.J.numpy(), J_all[:, :k].numpy(), atol=TOL, rtol=0)
    if scene in ("box", "mixed"):   # the placement does what it is for: spheres inside and out
        d = obstacles[0].signed_distance(ref_kin.sphere_centers())
        assert (d < 0).any() and (d > 0).any(), d


def test_box_placement_has_spheres_inside_and_on_both_sides(robots):
    """What the box scenes are for: at the yumi_right q the tests use, centres inside the box (there
    the gradient is a face normal: a unit vector along a box axis) and outside on both sides of it."""
    ref_robot, fast_robot = robots["yumi_right"]
    q = random_q(ref_robot, 1, seed=seed_of("yumi_right", "box", 1))
    c = ref_robot.kinematics(q).sphere_centers()[0]
    box = scenes(c)["box"][0]
    local = (c - box.center) @ box.rotation
    inside = (local.abs() < box.half_extents).all(-1)
    assert inside.sum() >= 2
    assert ((local[~inside] > box.half_extents).any(0) & (local[~inside] < -box.half_extents).any(0)).any()
    d, g = box.distance_and_gradient(c)
    g_local = g[inside] @ box.rotation
    assert torch.allclose(g_local.abs().max(-1).values, torch.ones(int(inside.sum()), dtype=torch.float64))
    rows = SphereClearance.for_robot(ref_robot, [box]).compute(fast_robot.kinematics(q))
    np.testing.assert_allclose(rows.e[0].numpy(), (d - ref_robot.sphere_radii).numpy(), atol=TOL, rtol=0)


def near_kink(obstacle, c: torch.Tensor, margin: float = 1e-3) -> torch.Tensor:
    """(B,S) centres within ``margin`` of where the obstacle's distance is not smooth (a box's
    medial surfaces and edges, a sphere's centre, a cylinder's axis)."""
    if isinstance(obstacle, Box):
        q = ((c - obstacle.center) @ obstacle.rotation).abs() - obstacle.half_extents
        top2 = q.topk(2, dim=-1).values
        inside = q.max(-1).values < 0
        return (inside & (top2[..., 0] - top2[..., 1] < margin)) | (obstacle.signed_distance(c).abs() < margin)
    if isinstance(obstacle, Sphere):
        return (c - obstacle.center).norm(dim=-1) < margin
    if isinstance(obstacle, Cylinder):
        return obstacle.line.distance(c) < margin
    return torch.zeros(c.shape[:2], dtype=torch.bool)


@pytest.mark.parametrize("name", ROBOTS)
def test_compiled_jacobian_matches_finite_differences(robots, name):
    """An independent reference: central differences of the compiled e along each joint."""
    ref_robot, fast_robot = robots[name]
    q = random_q(ref_robot, 3, seed=7)
    c = ref_robot.kinematics(q).sphere_centers()
    obstacles = scenes(c[0])["mixed"]
    task = SphereClearance.for_robot(ref_robot, obstacles)
    J = task.compute(fast_robot.kinematics(q)).J
    h = 1e-6
    fd = torch.stack([(task.compute(fast_robot.kinematics(q + h * dq)).e
                       - task.compute(fast_robot.kinematics(q - h * dq)).e) / (2 * h)
                      for dq in torch.eye(ref_robot.n_dof, dtype=torch.float64)], dim=-1)
    keep = ~torch.cat([near_kink(o, c) for o in obstacles], dim=1)   # (B, S*O), obstacle-major
    assert keep.float().mean() > 0.9
    np.testing.assert_allclose(J[keep].numpy(), fd[keep].numpy(), atol=1e-6, rtol=0)
    assert J.abs().max() > 0.1   # rows that move


def test_degenerate_points_follow_geometry_tie_rules():
    """Centres placed exactly on the degenerate points (box centre with equal extents: the first
    maximal axis; a box face: out_norm 0, the face normal; medial planes; a sphere obstacle's centre
    and a cylinder's axis: gradient 0 by the 1e-12 clamp), on identity frames so that the centres are
    exact: e and the gradient (read off J) as geometry.py gives them."""
    ext = _clearance_extension()
    pts = torch.tensor([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, -0.1, 0.0], [0.05, 0.05, 0.0],
                        [-0.05, -0.05, 0.05], [0.2, 0.0, -0.1], [-0.2, 0.1, 0.0], [0.0, 0.0, -0.1],
                        [0.1, 0.1, 0.1], [-0.1, 0.0, 0.1]], dtype=torch.float64)
    S = len(pts)
    radii = torch.full((S,), 0.01, dtype=torch.float64)
    obstacles = [Box([0.0, 0.0, 0.0], [0.1, 0.1, 0.1]), Sphere([0.0, 0.0, 0.0], 0.3),
                 Cylinder([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.2), Plane([0.0, 0.0, 1.0], 0.0)]
    task = SphereClearance(obstacles, radii)
    kinds, params, r = task._obstacle_arrays()
    frames = np.tile(np.eye(4), (2, 1, 1, 1))   # (F=2, B=1, 4, 4)
    # three prismatic joints along x, y, z on frame 1: J's columns are the gradient itself
    e, J = ext.rows(frames, np.ones(S, dtype=np.int64), pts.numpy(), r, kinds, params, None,
                    np.ones(3, dtype=np.int64), np.eye(3), np.zeros(3, dtype=bool), np.ones((2, 3), dtype=bool))
    d, g = zip(*(o.distance_and_gradient(pts) for o in obstacles), strict=True)
    np.testing.assert_allclose(e[0], (torch.cat(d) - torch.cat([radii] * 4)).numpy(), atol=1e-15, rtol=0)
    np.testing.assert_allclose(J[0], torch.cat(g).numpy(), atol=1e-15, rtol=0)
    assert J[0, 0].tolist() == [1.0, 0.0, 0.0]     # box centre: the first of three equal axes, +
    assert J[0, 2].tolist() == [0.0, -1.0, 0.0]    # on a face: that face's normal
    assert J[0, S].tolist() == [0.0, 0.0, 0.0]     # sphere obstacle's centre
    assert J[0, 2 * S].tolist() == [0.0, 0.0, 0.0]  # on the cylinder's axis


def test_n_closest_ties_are_kept_by_row():
    """Equal e (three spheres at one point, rows 1, 2, 4): kept lowest row first. Their frames differ
    in which of two prismatic joints (along x, the plane's normal) moves them, so J tells them apart."""
    ext = _clearance_extension()
    pts = np.array([[0.3, 0, 0], [0.2, 0, 0], [0.2, 0, 0], [0.5, 0, 0], [0.2, 0, 0]])
    task = SphereClearance([Plane([1.0, 0, 0], 0.0)], np.full(5, 0.05))
    kinds, params, r = task._obstacle_arrays()
    args = dict(frames=np.tile(np.eye(4), (3, 1, 1, 1)), sphere_frame=np.array([0, 1, 2, 0, 0]), sphere_local=pts,
                radii=r, kinds=kinds, params=params, dof_frame=np.zeros(2, dtype=np.int64),
                dof_axis=np.array([[1.0, 0, 0], [1.0, 0, 0]]), revolute=np.zeros(2, dtype=bool),
                ancestor=np.array([[False, False], [True, False], [False, True]]))
    for k, rows in ((2, [1, 2]), (4, [1, 2, 4, 0])):
        e, J = ext.rows(n_closest=k, **args)
        np.testing.assert_allclose(e[0], [0.15, 0.15, 0.15, 0.25][:k], atol=1e-15, rtol=0)
        want = {0: [0, 0], 1: [1, 0], 2: [0, 1], 4: [0, 0]}
        np.testing.assert_array_equal(J[0], [want[i] for i in rows])
    e, J = ext.rows(n_closest=None, **args)   # all rows: in row order
    np.testing.assert_array_equal(J[0], [[0, 0], [1, 0], [0, 1], [0, 0], [0, 0]])


def test_moved_obstacle_is_seen(robots):
    """The obstacle parameters are cached on the task: an obstacle moved in place (the viewer's demo
    does center.add_) or replaced is picked up at the next compute."""
    ref_robot, fast_robot = robots["panda"]
    q = random_q(ref_robot, 2, seed=3)
    box = scenes(ref_robot.kinematics(q).sphere_centers()[0])["box"][0]
    task = SphereClearance.for_robot(ref_robot, [box], n_closest=5)
    task.compute(fast_robot.kinematics(q))
    box.center.add_(torch.tensor([0.03, -0.02, 0.01], dtype=torch.float64))
    fast, ref = task.compute(fast_robot.kinematics(q)), task.compute(ref_robot.kinematics(q))
    np.testing.assert_allclose(fast.e.numpy(), sorted_rows(ref.e, ref.J)[0].numpy(), atol=TOL, rtol=0)
    task.obstacles = [Sphere([0.3, 0.1, 0.5], 0.1)]
    fast, ref = task.compute(fast_robot.kinematics(q)), task.compute(ref_robot.kinematics(q))
    np.testing.assert_allclose(fast.e.numpy(), sorted_rows(ref.e, ref.J)[0].numpy(), atol=TOL, rtol=0)


# ------------------------------------------------------------------ a hierarchy step
PLATE = Box([0.413, -0.256, 0.231], [0.07, 0.07, 0.004], axis_rotation("z", 50.0) @ axis_rotation("x", 23.0))


def test_compiled_rows_hierarchy_step_equals_torch_step(robots):
    """Along a closed-loop reach past the plate (the clearance rows bind), B = 1, 5 and an unbatched q."""
    ref_robot, fast_robot = robots["yumi_right"]
    assert_plate_reach_matches_torch(ref_robot, fast_robot, PLATE)


# ------------------------------------------------------------------ inputs
def test_wrong_radii_count_is_an_input_error(robots):
    ref_robot, fast_robot = robots["yumi_right"]
    task = SphereClearance([PLATE], [0.05] * 7)
    with pytest.raises(InputError, match=r"compiled_rows=True: argument 'radii': 7 radii but the robot has 21"):
        task.compute(fast_robot.kinematics(ref_robot.q_home))


@pytest.mark.parametrize("attr, value, culprit", [
    ("ancestors_np", np.ones((3, 7), dtype=bool), "ancestor"),
    ("ancestors_np", np.ones((8, 7)), "ancestor"),               # float, not bool
    ("dof_axes_np", np.ones((7, 3), dtype=np.float32), "dof_axis"),
    ("dof_frames_np", np.full(7, 99), "dof_frame"),               # out of range
    ("sphere_frames_np", np.zeros(21, dtype=np.int32), "sphere_frame"),
    ("sphere_local3_np", np.zeros((20, 3)), "sphere_local"),
    ("dof_revolute_np", np.ones(6, dtype=bool), "revolute"),
])
def test_bad_robot_arrays_are_input_errors_naming_them(robots, monkeypatch, attr, value, culprit):
    ref_robot, _ = robots["yumi_right"]
    robot = Robot.load("yumi_right").use_kinematics("pinocchio", compiled_rows=True)
    monkeypatch.setattr(robot.tables, attr, value)
    task = SphereClearance.for_robot(ref_robot, [PLATE])
    with pytest.raises(InputError, match=rf"argument '{culprit}'"):
        task.compute(robot.kinematics(ref_robot.q_home))


def test_bad_extension_arguments_name_them():
    ext = _clearance_extension()
    frames = np.tile(np.eye(4), (1, 2, 1, 1))
    good = dict(frames=frames, sphere_frame=np.zeros(2, dtype=np.int64), sphere_local=np.zeros((2, 3)),
                radii=np.ones(2), kinds=np.zeros(1, dtype=np.int64),
                params=np.array([[0.0] * 3 + list(np.eye(3).ravel()) + [0.1] * 3]), n_closest=None,
                dof_frame=np.zeros(1, dtype=np.int64), dof_axis=np.array([[0.0, 0, 1]]),
                revolute=np.ones(1, dtype=bool), ancestor=np.ones((1, 1), dtype=bool))
    e, J = ext.rows(**good)
    assert e.shape == (2, 2) and J.shape == (2, 2, 1)
    for key, value in [("frames", frames[..., :3]), ("frames", frames.astype(np.float32)),
                       ("frames", np.asfortranarray(frames)), ("kinds", np.array([4])),
                       ("params", np.full((1, 15), np.nan)), ("params", np.zeros((2, 15))), ("n_closest", 0),
                       ("n_closest", 3), ("radii", np.ones(3))]:
        with pytest.raises(ValueError, match=rf"argument '{key}'"):
            ext.rows(**{**good, key: value})


def test_missing_extension_is_an_input_error(robots, monkeypatch):
    ref_robot, fast_robot = robots["yumi_right"]
    task = SphereClearance.for_robot(ref_robot, [PLATE], n_closest=8)
    monkeypatch.setitem(sys.modules, "stess_torch.robot.kinematics._clearance", None)
    with pytest.raises(InputError, match=r"compiled_rows=True needs the C\+\+ extension.*pip install -e \..*"
                                         r"build_ext --inplace"):
        task.compute(fast_robot.kinematics(ref_robot.q_home))
    # without compiled_rows the extension is not asked for: the torch rows, as always
    plain = Robot.load("yumi_right").use_kinematics("pinocchio")
    assert task.compute(plain.kinematics(ref_robot.q_home[None])).e.shape == (1, 8)


def test_compiled_rows_follow_the_frames(robots):
    """"auto" above max_batch runs pytorch-kinematics: compiled rows there too (CPU float64, no grad);
    a q that needs gradients gets pytorch-kinematics and the torch rows at any batch size."""
    robot = Robot.load("iiwa").use_kinematics("auto", max_batch=2, compiled_rows=True)
    q = random_q(robot, 4, seed=5)
    small, big = robot.kinematics(q[:2]), robot.kinematics(q)
    assert type(small) is CompiledKinematics and small.compiled_rows
    assert type(big) is not CompiledKinematics and big.compiled_rows
    q.requires_grad_(True)
    assert not robot.kinematics(q[:1]).compiled_rows and not robot.kinematics(q).compiled_rows
    with torch.no_grad():   # grad mode off: no gradient to carry
        assert robot.kinematics(q).compiled_rows
