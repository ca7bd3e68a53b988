"""The C++ point rows (Kinematics.position/point_jacobian/axis/axis_jacobian/ee_* with compiled_rows,
robot/kinematics/_clearance.cpp's point()) and the C++ rows on pytorch-kinematics' frames: against the torch path on
the known robots and a chain with a prismatic joint, against finite differences, the rule for when they
act (CPU float64 frames, no gradient to carry), a closed loop, and their input checks."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("pinocchio", reason="the 'fast' extra (package pin) is not installed")

from stess_torch.errors import InputError, UnknownLinkError  # noqa: E402
from stess_torch.geometry import Box, Cylinder, Plane, Sphere, axis_rotation  # noqa: E402
from stess_torch.hierarchy.task_hierarchy import TaskHierarchy  # noqa: E402
from stess_torch.robot import Robot  # noqa: E402
from stess_torch.robot.kinematics import Kinematics  # noqa: E402
from stess_torch.robot.kinematics.compiled_kinematics import CompiledKinematics  # noqa: E402
from stess_torch.tasks import FirstOrder, PointPosition, Task  # noqa: E402
from stess_torch.tasks.clearance import SphereClearance, _clearance_extension  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from conftest import assert_plate_reach_matches_torch, require_compiled_clearance  # noqa: E402

require_compiled_clearance()   # CI builds it (pip install -e .): there this module runs, or fails

YUMI_URDF = Path(__file__).resolve().parents[1] / "stess_torch" / "assets" / "yumi" / "yumi_right.urdf"
ROBOTS = ("yumi_right", "panda", "iiwa", "yumi_finger")   # yumi_finger: a prismatic joint last
SOURCES = ("pinocchio", "torch")   # where the compiled robot's frames come from (its kinematics mode)
TOL = 1e-12
EXT = "stess_torch.robot.kinematics._clearance"


def load(name: str) -> Robot:
    """The robot on the reference path (pytorch-kinematics, torch rows), not the fastest default."""
    if name == "yumi_finger":
        robot = Robot.from_urdf(YUMI_URDF, end_link="gripper_r_finger_r", tcp_offset=(0.004, -0.003, 0.01))
    else:
        robot = Robot.load(name)
    return robot.use_kinematics("torch")


@pytest.fixture(scope="module")
def robots():
    """name -> {"ref": the reference robot (torch rows), "pinocchio"/"torch": compiled rows on those frames}."""
    return {name: {"ref": load(name), **{src: load(name).use_kinematics(src, compiled_rows=True) for src in SOURCES}}
            for name in ROBOTS}


def random_q(robot, B, seed):
    u = torch.rand(B, robot.n_dof, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    lo, hi = robot.q_lower.clamp(min=-math.pi), robot.q_upper.clamp(max=math.pi)
    return lo + (0.05 + 0.9 * u) * (hi - lo)


def middle_link(robot) -> str:
    """A link that some joints move and others do not: its Jacobians have zero columns."""
    f = robot.tables.dof_frames[robot.n_dof // 2].item()
    return robot.link_names[f]


class Spy:
    """Stands in for the extension in sys.modules: counts its calls, passes them on."""

    def __init__(self, ext):
        self.ext, self.calls = ext, {"point": 0, "rows": 0}

    def point(self, *a, **k):
        self.calls["point"] += 1
        return self.ext.point(*a, **k)

    def rows(self, *a, **k):
        self.calls["rows"] += 1
        return self.ext.rows(*a, **k)


@pytest.fixture
def spy(monkeypatch):
    s = Spy(_clearance_extension())
    monkeypatch.setitem(sys.modules, EXT, s)
    return s


def queries(robot, B: int | None):
    """(label, method name, args) of every point/axis query the tests compare: the end effector, a middle link
    and the end link with the default point, a (3,) point, a (1,3) and a (B,3) one, and axes (3,) and (B,3)."""
    gen = torch.Generator().manual_seed(11)
    b = B or 1
    pB = 0.1 * torch.randn(b, 3, generator=gen, dtype=torch.float64)
    aB = torch.randn(b, 3, generator=gen, dtype=torch.float64)
    out = [("ee", "ee_position", ()), ("ee", "ee_jacobian", ())]
    for link in (middle_link(robot), robot.link_names[-1]):
        points = [None, [0.03, -0.02, 0.05], pB[:1]] + ([pB] if B else [])
        for i, p in enumerate(points):
            out += [(f"{link} point {i}", "position", (link, p)), (f"{link} point {i}", "point_jacobian", (link, p))]
        for i, a in enumerate([[0.3, -0.4, 0.5]] + ([aB] if B else [])):
            out += [(f"{link} axis {i}", "axis", (link, a)), (f"{link} axis {i}", "axis_jacobian", (link, a))]
    return out


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("source", SOURCES)
@pytest.mark.parametrize("B", [1, 5, None])   # None: an unbatched q (n,)
def test_point_rows_equal_torch_rows(robots, spy, name, source, B):
    ref_robot, fast_robot = robots[name]["ref"], robots[name][source]
    q = random_q(ref_robot, B or 1, seed=B or 0)
    q = q if B else q[0]
    ref, fast = ref_robot.kinematics(q), fast_robot.kinematics(q)
    assert type(fast) is (CompiledKinematics if source == "pinocchio" else Kinematics) and fast.compiled_rows
    assert not ref.compiled_rows
    zero_columns = 0
    for label, method, args in queries(ref_robot, B):
        want, got = getattr(ref, method)(*args), getattr(fast, method)(*args)
        assert got.shape == want.shape and got.dtype == want.dtype and not got.requires_grad, (label, method)
        np.testing.assert_allclose(got.numpy(), want.numpy(), atol=TOL, rtol=0, err_msg=f"{label} {method}")
        if method == "point_jacobian":
            zero_columns += int((want.reshape(-1, 3, ref_robot.n_dof) == 0).all(1).all(0).sum())
    assert zero_columns > 0   # the middle link's columns of the joints after it: the ancestor mask is tested
    assert spy.calls["point"] == len(queries(ref_robot, B)) - 1   # all from C++, the end effector's in one call
    assert fast._basis is None   # the Jacobian basis (NumPy or torch) was never built


@pytest.mark.parametrize("name", ROBOTS)
def test_point_jacobians_match_finite_differences(robots, name):
    """An independent reference: central differences of the compiled positions and axes along each joint."""
    fast_robot = robots[name]["torch"]
    q = random_q(fast_robot, 3, seed=4)
    link = middle_link(fast_robot)
    point, axis = torch.tensor([0.04, 0.03, -0.06], dtype=torch.float64), [0.2, -0.5, 0.6]
    cases = [(lambda k: k.ee_position(), lambda k: k.ee_jacobian()),
             (lambda k: k.position(link, point), lambda k: k.point_jacobian(link, point)),
             (lambda k: k.axis(link, axis), lambda k: k.axis_jacobian(link, axis))]
    h = 1e-6
    for value, jacobian in cases:
        J = jacobian(fast_robot.kinematics(q))
        fd = torch.stack([(value(fast_robot.kinematics(q + h * dq)) - value(fast_robot.kinematics(q - h * dq)))
                          / (2 * h) for dq in torch.eye(fast_robot.n_dof, dtype=torch.float64)], dim=-1)
        np.testing.assert_allclose(J.numpy(), fd.numpy(), atol=1e-8, rtol=0)
        assert J.abs().max() > 0.05


def scene(c: torch.Tensor) -> list:
    """A box, a sphere, a plane and a cylinder among the sphere centres c (S,3), off any centre."""
    S = len(c)
    a = c[S // 2]
    return [Box(a + torch.tensor([0.011, -0.007, 0.005], dtype=torch.float64), [0.12, 0.07, 0.045],
                axis_rotation("z", 35.0) @ axis_rotation("x", 20.0)),
            Sphere(a + torch.tensor([0.02, 0.01, -0.015], dtype=torch.float64), 0.09),
            Plane.through(a + torch.tensor([0.003, 0.002, -0.001], dtype=torch.float64), [0.3, -0.5, 0.8]),
            Cylinder(a + torch.tensor([0.013, -0.004, 0.0], dtype=torch.float64), [0.2, 0.9, -0.3], 0.06)]


def sorted_rows(e, J):
    """Rows in ascending e, ties by row number: the compiled path's order with n_closest."""
    order = torch.from_numpy(np.lexsort((np.arange(e.shape[1])[None].repeat(len(e), 0), e.numpy()), axis=1))
    return e.gather(1, order), J.gather(1, order[..., None].expand(-1, -1, J.shape[-1]))


@pytest.mark.parametrize("name", ("yumi_right", "panda", "iiwa"))
@pytest.mark.parametrize("B", [3, 1024])
def test_rows_on_pytorch_kinematics_frames_equal_torch_rows(robots, spy, name, B):
    """"auto" above max_batch and "torch": pytorch-kinematics' frames, the clearance and the end effector's
    rows from C++ on them (a view of the frames, no copy)."""
    ref_robot = robots[name]["ref"]
    q = random_q(ref_robot, B, seed=B)
    ref = ref_robot.kinematics(q)
    obstacles = scene(ref.sphere_centers()[0])
    for fast_robot in (robots[name]["torch"], load(name).use_kinematics("auto", max_batch=2, compiled_rows=True)):
        fast = fast_robot.kinematics(q)
        assert type(fast) is Kinematics and fast.compiled_rows
        assert np.shares_memory(fast._frames_np, fast._frames.numpy())
        for k in (None, 12):
            task = SphereClearance.for_robot(ref_robot, obstacles, margin=0.01, n_closest=k)
            want, got = task.compute(ref), task.compute(fast)
            e, J = (want.e, want.J) if k is None else sorted_rows(want.e, want.J)
            np.testing.assert_allclose(got.e.numpy(), e.numpy(), atol=TOL, rtol=0)
            np.testing.assert_allclose(got.J.numpy(), J.numpy(), atol=TOL, rtol=0)
        for method in ("ee_position", "ee_jacobian"):
            np.testing.assert_allclose(getattr(fast, method)().numpy(), getattr(ref, method)().numpy(),
                                       atol=TOL, rtol=0)
        link = middle_link(ref_robot)
        np.testing.assert_allclose(fast.point_jacobian(link, [0.01, 0.02, 0.03]).numpy(),
                                   ref.point_jacobian(link, [0.01, 0.02, 0.03]).numpy(), atol=TOL, rtol=0)
        assert fast._basis is None and fast._centers is None
    assert spy.calls["rows"] == 4 and spy.calls["point"] == 4


def test_ee_rows_are_one_call_and_cached(robots, spy):
    kin = robots["panda"]["torch"].kinematics(random_q(robots["panda"]["ref"], 2, seed=1))
    p = kin.ee_position()
    assert kin.ee_jacobian() is kin.ee_jacobian() and kin.ee_position() is p
    assert spy.calls["point"] == 1
    kin = robots["panda"]["torch"].kinematics(random_q(robots["panda"]["ref"], 2, seed=1))
    kin.ee_jacobian(), kin.ee_position()
    assert spy.calls["point"] == 2


# ------------------------------------------------------------------ when the C++ rows act
def test_gradients_take_the_torch_rows_and_flow(robots, spy):
    """A q that requires grad (grad mode on): pytorch-kinematics' frames with a graph, the torch rows in every
    mode, and the gradients reach q; with grad mode off the same q gets the C++ rows."""
    ref_robot = robots["iiwa"]["ref"]
    q0 = random_q(ref_robot, 3, seed=2)
    J_ref = ref_robot.kinematics(q0).ee_jacobian()
    obstacles = scene(ref_robot.kinematics(q0).sphere_centers()[0])
    task = SphereClearance.for_robot(ref_robot, obstacles, n_closest=6)
    for mode in ("torch", "auto"):
        robot = load("iiwa").use_kinematics(mode, compiled_rows=True)
        q = q0.clone().requires_grad_(True)
        kin = robot.kinematics(q)
        assert type(kin) is Kinematics and not kin.compiled_rows
        p, J = kin.ee_position(), kin.ee_jacobian()
        rows = task.compute(kin)
        assert p.requires_grad and J.requires_grad and rows.J.requires_grad
        (grad,) = torch.autograd.grad(p[:, 2].sum(), q, retain_graph=True)
        np.testing.assert_allclose(grad.numpy(), J_ref[:, 2].numpy(), atol=TOL, rtol=0)
        (grad,) = torch.autograd.grad(rows.e.sum(), q)
        assert grad.abs().max() > 0
        with torch.no_grad():
            assert robot.kinematics(q).compiled_rows
    assert spy.calls == {"point": 0, "rows": 0}


def test_a_point_that_requires_grad_takes_the_torch_path(robots, spy):
    """q without gradients but a point with one (grad mode on): that call goes through torch, and the
    gradient reaches the point; the other calls stay in C++."""
    robot = robots["panda"]["torch"]
    kin = robot.kinematics(random_q(robot, 2, seed=3))
    link = middle_link(robot)
    point = torch.tensor([0.1, 0.0, 0.05], dtype=torch.float64, requires_grad=True)
    p = kin.position(link, point)
    assert p.requires_grad and spy.calls["point"] == 0
    (grad,) = torch.autograd.grad(p[:, 0].sum(), point)
    R = kin.transform(link)[:, :3, :3]
    np.testing.assert_allclose(grad.numpy(), R[:, 0].sum(0).numpy(), atol=TOL, rtol=0)   # d p_x / d point = R[0]
    kin.position(link, point.detach()), kin.ee_position()
    assert spy.calls["point"] == 2


def test_float32_robot_takes_the_torch_rows(robots, spy):
    for mode in ("torch", "auto"):
        robot = load("yumi_right").to(dtype=torch.float32).use_kinematics(mode, compiled_rows=True)
        plain = load("yumi_right").to(dtype=torch.float32)
        q = random_q(robots["yumi_right"]["ref"], 2, seed=6).float()
        kin, ref = robot.kinematics(q), plain.kinematics(q)
        assert not kin.compiled_rows
        link = middle_link(robot)
        for method, args in (("ee_position", ()), ("ee_jacobian", ()), ("point_jacobian", (link, [0.0, 0.1, 0.0])),
                             ("axis_jacobian", (link, [1.0, 0.0, 0.0]))):
            got, want = getattr(kin, method)(*args), getattr(ref, method)(*args)
            assert got.dtype == torch.float32 and torch.equal(got, want)   # the same path: bit for bit
        task = SphereClearance.for_robot(robot, [Box([0.4, -0.25, 0.2], [0.07, 0.07, 0.004])], n_closest=8)
        assert torch.equal(task.compute(kin).J, task.compute(ref).J)
    assert spy.calls == {"point": 0, "rows": 0}


def test_differentiable_roll_out_mixes_the_paths_and_keeps_its_gradient(robots):
    """A differentiable 3-step roll-out from a constant q0 towards a target that requires grad: at q0 the
    frames carry no gradient (C++ rows, constants of the graph), from q1 on they do (torch rows). The
    gradient of the final end-effector position with respect to the target equals the default robot's."""
    from stess_torch.tasks import JointLimitDynamics, JointPositions

    grads = {}
    for label in ("ref", "torch"):
        robot = robots["yumi_right"][label]
        target = torch.tensor([0.45, -0.25, 0.2], dtype=torch.float64, requires_grad=True)
        reach = Task("reach", PointPosition(target), FirstOrder(2.0))
        limits = Task("limits", JointPositions.for_robot(robot, margin=0.05), JointLimitDynamics(5.0, robot.qd_max))
        clearance = Task("avoid_plate", SphereClearance.for_robot(robot, [PLATE], margin=0.01, n_closest=8),
                         FirstOrder(5.0))
        h = TaskHierarchy(robot, [limits, clearance, reach], solver="daqp", differentiable=True)
        q = robot.q_home.unsqueeze(0).repeat(2, 1)
        q[1] += 0.03
        kinds = []
        for _ in range(3):
            kinds.append(robot.kinematics(q).compiled_rows)
            q = q + 0.05 * h(q)
        (grads[label],) = torch.autograd.grad(robot.kinematics(q).ee_position().sum(), target)
        assert kinds == ([False] * 3 if label == "ref" else [True, False, False])
    assert grads["ref"].abs().max() > 0.01
    np.testing.assert_allclose(grads["torch"].numpy(), grads["ref"].numpy(), atol=1e-10, rtol=0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_gpu_robot_takes_the_torch_rows(robots, spy):
    robot = load("panda").to(device="cuda").use_kinematics("torch", compiled_rows=True)
    kin = robot.kinematics(random_q(robots["panda"]["ref"], 4, seed=1).cuda())
    assert not kin.compiled_rows and kin.ee_jacobian().device.type == "cuda"
    assert spy.calls == {"point": 0, "rows": 0}


def test_default_robot_never_asks_for_the_extension(robots, monkeypatch):
    """compiled_rows off (the default, in every mode): the extension is not even looked up."""
    monkeypatch.setitem(sys.modules, EXT, None)   # importing it would fail
    for robot in (load("panda"), load("panda").use_kinematics("auto"), load("panda").use_kinematics("pinocchio")):
        q = random_q(robot, 2, seed=1)
        kin = robot.kinematics(q)
        assert not kin.compiled_rows
        link = middle_link(robot)
        kin.ee_position(), kin.ee_jacobian(), kin.position(link, [0.0, 0.0, 0.1]), kin.point_jacobian(link)
        kin.axis(link, [0.0, 0.0, 1.0]), kin.axis_jacobian(link, [0.0, 0.0, 1.0])
        SphereClearance.for_robot(robot, [Box([0.4, 0.0, 0.4], [0.1, 0.1, 0.1])], n_closest=4).compute(kin)


# ------------------------------------------------------------------ a closed loop
PLATE = Box([0.413, -0.256, 0.231], [0.07, 0.07, 0.004], axis_rotation("z", 50.0) @ axis_rotation("x", 23.0))


@pytest.mark.parametrize("source", SOURCES)
def test_closed_loop_steps_equal_torch_steps(robots, spy, source):
    """60 steps of a reach past the plate (its clearance rows bind), B = 5, 1 and an unbatched q: the step
    with the C++ rows (clearance and end effector) within 1e-9 of the torch step."""
    ref_robot, fast_robot = robots["yumi_right"]["ref"], robots["yumi_right"][source]
    assert_plate_reach_matches_torch(ref_robot, fast_robot, PLATE)
    assert spy.calls["point"] == spy.calls["rows"] == 180   # every step's reach and clearance in C++


def test_exp2_roll_out_with_the_policy_equals_torch(robots):
    """The Exp 2 setup (build_reach: the RBF policy's move slot reads the end effector's position) driven by a
    fixed small policy: 60 steps with compiled_rows on pytorch-kinematics' frames within 1e-9 of the torch ones."""
    from stess_torch.experiments.reach import build_reach
    from stess_torch.policies.rbf import RBFPolicy
    from stess_torch.runs.config import compose_config

    exp = compose_config(["exp=reach3d_avoid", "sim=kinematic"]).exp
    qs = {}
    for label, robot in (("ref", robots["yumi_right"]["ref"]), ("fast", robots["yumi_right"]["torch"])):
        setup = build_reach(exp, robot, solver="daqp")
        policy = RBFPolicy(setup.kernel_centers.to(torch.float64), setup.out_dim)
        with torch.no_grad():
            policy.set_flat(0.1 * torch.randn(policy.n_params, generator=torch.Generator().manual_seed(0),
                                               dtype=torch.float64))
        setup.hierarchy.task("move").dynamics.set_policy(policy)
        q = setup.q0.unsqueeze(0).expand(3, -1).clone()
        q[1:] += 0.01
        path = []
        with torch.no_grad():
            for _ in range(60):
                q = q + 0.01 * setup.hierarchy.step(q).qdot
                path.append(q)
        qs[label] = torch.stack(path)
    assert (qs["ref"][-1] - qs["ref"][0]).abs().max() > 0.05   # the arm moved
    np.testing.assert_allclose(qs["fast"].numpy(), qs["ref"].numpy(), atol=1e-9, rtol=0)


# ------------------------------------------------------------------ inputs
@pytest.mark.parametrize("source", SOURCES)
def test_bad_points_are_the_same_input_errors_as_on_the_torch_path(robots, source):
    ref_robot, fast_robot = robots["panda"]["ref"], robots["panda"][source]
    q = random_q(ref_robot, 5, seed=1)
    link = middle_link(ref_robot)
    cases = [("position", (link, torch.zeros(2, 3)), InputError, r"point: expected shape \(3,\) or \(5, 3\), got"),
             ("point_jacobian", (link, [1.0, 2.0]), InputError, r"point: expected shape"),
             ("position", (link, torch.zeros(5, 4)), InputError, r"point: expected shape"),
             ("axis", (link, None), InputError, r"axis_local is required"),
             ("axis_jacobian", (link, torch.zeros(3, 3)), InputError, r"axis_local: expected shape"),
             ("position", ("no_such_link",), UnknownLinkError, r"unknown link 'no_such_link'"),
             ("point_jacobian", ("no_such_link", [0.0, 0.0, 0.0]), UnknownLinkError, r"unknown link")]
    for batch_q in (q, q[0]):
        ref, fast = ref_robot.kinematics(batch_q), fast_robot.kinematics(batch_q)
        assert fast.compiled_rows
        for method, args, error, match in cases:
            messages = []
            for kin in (ref, fast):
                with pytest.raises(error, match=match if batch_q.ndim == 2 else None) as info:
                    getattr(kin, method)(*args)
                messages.append(str(info.value))
            assert messages[0] == messages[1], (method, args)


def test_bad_robot_arrays_are_input_errors_naming_them(monkeypatch):
    for attr, value, culprit in [("ancestors_np", np.ones((3, 7), dtype=bool), "ancestor"),
                                 ("dof_axes_np", np.ones((7, 3), dtype=np.float32), "dof_axis"),
                                 ("dof_frames_np", np.full(7, 99), "dof_frame"),
                                 ("dof_revolute_np", np.ones(6, dtype=bool), "revolute"),
                                 ("tcp_np", np.zeros((2, 3)), "local")]:
        robot = load("panda").use_kinematics("torch", compiled_rows=True)
        monkeypatch.setattr(robot.tables, attr, value)
        with pytest.raises(InputError, match=rf"ee_position, compiled_rows=True: argument '{culprit}'"):
            robot.kinematics(robot.q_home[None]).ee_jacobian()


def test_bad_extension_arguments_name_them():
    ext = _clearance_extension()
    frames = np.tile(np.eye(4), (2, 5, 1, 1))   # F = 2, B = 5
    good = dict(frames=frames, frame=1, local=np.zeros((1, 3)), w=1.0, jacobian=True,
                dof_frame=np.ones(3, dtype=np.int64), dof_axis=np.eye(3), revolute=np.zeros(3, dtype=bool),
                ancestor=np.array([[False] * 3, [True] * 3]))
    x, J = ext.point(**good)
    assert x.shape == (5, 3) and J.shape == (5, 3, 3)
    x, J = ext.point(**{**good, "jacobian": False})
    assert x.shape == (5, 3) and J is None
    for key, value in [("frames", frames.astype(np.float32)), ("frames", frames[..., :3]), ("frame", 2),
                       ("frame", -1), ("local", np.zeros((2, 3))), ("local", np.zeros(3)),
                       ("local", np.zeros((1, 3), dtype=np.float32)), ("w", 0.5), ("dof_frame", np.full(3, 2)),
                       ("dof_axis", np.eye(3)[:2]), ("ancestor", np.ones((2, 3)))]:
        with pytest.raises(ValueError, match=rf"argument '{key}'"):
            ext.point(**{**good, key: value})


def test_point_on_hand_placed_frames():
    """Exact cases: prismatic joints along x, y, z move a point by the identity and a direction not at all;
    a revolute joint about z at (1, 0, 0) moves the point (1, 2, 0) by z x (0, 2, 0) = (-2, 0, 0)."""
    ext = _clearance_extension()
    frames = np.tile(np.eye(4), (2, 1, 1, 1))
    frames[1, 0, :3, 3] = [1.0, 0.0, 0.0]
    args = dict(dof_frame=np.ones(3, dtype=np.int64), dof_axis=np.eye(3), ancestor=np.ones((2, 3), dtype=bool))
    x, J = ext.point(frames, 1, np.array([[0.0, 2.0, 0.5]]), 1.0, True, revolute=np.zeros(3, dtype=bool), **args)
    assert x.tolist() == [[1.0, 2.0, 0.5]] and J[0].tolist() == np.eye(3).tolist()
    x, J = ext.point(frames, 1, np.array([[0.0, 2.0, 0.5]]), 0.0, True, revolute=np.zeros(3, dtype=bool), **args)
    assert x.tolist() == [[0.0, 2.0, 0.5]] and not J.any()
    revolute = np.ones(3, dtype=bool)
    x, J = ext.point(frames, 1, np.array([[0.0, 2.0, 0.0]]), 1.0, True, revolute=revolute, **args)
    assert J[0, :, 2].tolist() == [-2.0, 0.0, 0.0]
    x, J = ext.point(frames, 0, np.array([[0.0, 2.0, 0.0]]), 1.0, True, revolute=revolute,
                     **{**args, "ancestor": np.array([[False] * 3, [True] * 3])})
    assert not J.any()   # frame 0: no joint moves it


def test_missing_extension_is_an_input_error_naming_the_call(monkeypatch):
    robot = load("panda").use_kinematics("torch", compiled_rows=True)
    monkeypatch.setitem(sys.modules, EXT, None)
    kin = robot.kinematics(robot.q_home[None])
    with pytest.raises(InputError, match=r"ee_position: compiled_rows=True needs the C\+\+ extension.*build_ext"):
        kin.ee_position()
    with pytest.raises(InputError, match=r"point_jacobian: compiled_rows=True needs the C\+\+ extension"):
        kin.point_jacobian(middle_link(robot))
