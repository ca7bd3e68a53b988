"""Simulators against real PyBullet: clearance agreement, velocity tracking, scene.json, rendering, errors."""

import copy
import json

import numpy as np
import pytest
import torch

from stess_torch.geometry import Box, Cylinder, Plane, Sphere, quaternion_to_matrix
from stess_torch.robot import Robot
from stess_torch.sim import BulletSim, JointLimitError, KinematicSim, Scene, Simulator, make_sim
from stess_torch.sim.scene_robot import resolve_urdf

DT = 0.02


@pytest.fixture(scope="module")
def yumi():
    return Robot.load("yumi_right")


def plate_and_ball(**kw) -> Scene:
    """A thin plate and a ball where the random trajectories below reach: roughly a third of them collide."""
    return Scene("yumi_right", obstacles={"plate": Box([0.4, -0.3, 0.3], [0.15, 0.15, 0.005]),
                                          "ball": Sphere([0.35, -0.15, 0.4], 0.05)}, **kw)


def free_space() -> Scene:
    """Obstacles out of the arm's reach, so that nothing but the motors and gravity acts on it."""
    return Scene("yumi_right", obstacles={"far": Sphere([2.0, 0.0, 0.5], 0.05)})


def tilted_world() -> Scene:
    """Every primitive type, a rotated box, and a robot base that is moved and turned."""
    quat = torch.tensor([0.05, -0.1, 0.2, 1.0])
    quat = (quat / quat.norm()).tolist()
    return Scene("yumi_right", base_position=[0.05, -0.03, 0.1], base_orientation=quat, obstacles={
        "plate": Box([0.45, -0.25, 0.35], [0.15, 0.12, 0.005], quaternion_to_matrix([0.2, 0.1, 0.0, 1.0])),
        "ball": Sphere([0.3, -0.35, 0.5], 0.06),
        "floor": Plane.through([0.0, 0.0, 0.3], [0.1, 0.0, 1.0]),
        "pole": Cylinder([0.35, -0.45, 0.0], [0.2, 0.1, 1.0], 0.04),
    })


def random_trajectories(robot, B=8, T=25, seed=0) -> torch.Tensor:
    """(B*T, n) configurations of B constant-velocity joint-space roll-outs around q_home."""
    g = torch.Generator().manual_seed(seed)
    lo, hi = robot.q_lower + 0.3, robot.q_upper - 0.3
    q0 = (robot.q_home + (torch.rand(B, robot.n_dof, generator=g, dtype=torch.float64) * 2 - 1) * 0.5)
    q0 = torch.maximum(torch.minimum(q0, hi), lo)
    qdot = (torch.rand(B, robot.n_dof, generator=g, dtype=torch.float64) * 2 - 1)
    steps = DT * torch.arange(T, dtype=torch.float64).view(1, T, 1)
    return (q0.unsqueeze(1) + steps * qdot.unsqueeze(1)).reshape(-1, 7)


@pytest.mark.parametrize("make_scene", [plate_and_ball, tilted_world])
def test_kinematic_and_bullet_agree_on_clearance_and_collision(yumi, make_scene):
    scene = make_scene()
    Q = random_trajectories(yumi)
    kin = KinematicSim(yumi, scene, dt=DT, on_limit="record")
    kin.reset(Q)  # all configurations as one batch
    k_per, k_min, k_hit = kin.clearances(), kin.min_clearance(), kin.in_collision()

    with BulletSim(yumi, scene, dt=DT) as bullet:
        b_per = {name: [] for name in scene.obstacles}
        b_min, b_hit = [], []
        for q in Q:
            bullet.reset(q)
            for name, c in bullet.clearances().items():
                b_per[name].append(float(c[0]))
            b_min.append(float(bullet.min_clearance()[0]))
            b_hit.append(bool(bullet.in_collision()[0]))
    b_min, b_hit = torch.tensor(b_min, dtype=torch.float64), torch.tensor(b_hit)

    # The test means something only if the trajectories cover both sides of contact, and its edge.
    assert 0.1 < k_hit.double().mean() < 0.9
    assert ((k_min > 0) & (k_min < 0.05)).sum() >= 10
    for name in scene.obstacles:
        diff = (torch.tensor(b_per[name], dtype=torch.float64) - k_per[name]).abs().max()
        assert diff < 1e-4, f"{name}: clearances differ by {float(diff):.3g} m"
    assert (b_min - k_min).abs().max() < 1e-4
    decided = k_min.abs() > 1e-6  # a verdict exactly at contact may go either way
    assert torch.equal(b_hit[decided], k_hit[decided])


def test_bullet_tracks_a_constant_velocity(yumi):
    qdot = torch.tensor([0.3, -0.2, 0.25, 0.2, -0.4, 0.3, 0.5], dtype=torch.float64)
    with BulletSim(yumi, free_space(), dt=0.01) as sim:
        q0 = sim.reset(yumi.q_home)[0].clone()
        for _ in range(100):
            q = sim.step(qdot)
        assert q.shape == (7,) and q.dtype == torch.float64
        err = (q - (q0 + 100 * 0.01 * qdot)).abs().max()
        assert err < 1e-4, f"tracking error after 100 steps {float(err):.3g} rad"
        assert (sim.qd[0] - qdot).abs().max() < 1e-3
        # At rest the arm holds its pose against gravity.
        q1 = sim.q.clone()
        for _ in range(50):
            sim.step(torch.zeros(7))
        assert (sim.q - q1).abs().max() < 1e-4


def _per_step_tracking_errors(sim, robot, steps=60):
    """Per-step max |q_{t+1} − (q_t + dt·q̇_t)| under a changing command in free space."""
    sim.reset(robot.q_home)
    q, errs = sim.q[0].clone(), []
    for k in range(steps):
        qdot = torch.as_tensor(0.8 * np.sin(0.2 * k + np.arange(robot.n_dof)))
        sim.step(qdot)
        errs.append(float((sim.q[0] - (q + sim.dt * qdot)).abs().max()))
        q = sim.q[0].clone()
    return np.array(errs)


def test_bullet_dantzig_solver_tracks_the_command_to_rounding(yumi, capfd):
    """constraint_solver="dantzig" switches Bullet to its direct LCP solver: the commanded q̇ is met to
    rounding at most steps, where the default iterative solver stops ~1e-8 short. The switch's own
    printout does not reach stdout."""
    with BulletSim(yumi, free_space(), dt=0.01) as si:
        default = _per_step_tracking_errors(si, yumi)
    with BulletSim(yumi, free_space(), dt=0.01, constraint_solver="dantzig") as dz:
        direct = _per_step_tracking_errors(dz, yumi)
    assert np.median(direct) < 1e-12 < 1e-10 < np.median(default), (np.median(direct), np.median(default))
    assert direct.max() < 1e-6
    assert "Dantzig" not in capfd.readouterr().out
    with pytest.raises(ValueError, match=r"constraint_solver must be one of \['dantzig', 'si'\], got 'pgs'"):
        BulletSim(yumi, free_space(), constraint_solver="pgs")


def test_bullet_batch_runs_independent_worlds(yumi):
    Q = random_trajectories(yumi, B=3, T=1, seed=3)
    qdot = torch.full((3, 7), 0.1, dtype=torch.float64)
    with BulletSim(yumi, free_space()) as batch, BulletSim(yumi, free_space()) as single:
        batch.reset(Q)
        q_b = batch.step(qdot)
        assert q_b.shape == (3, 7) and batch.min_clearance().shape == (3,)
        for i in range(3):
            single.reset(Q[i : i + 1])
            assert torch.allclose(single.step(qdot[i : i + 1]), q_b[i : i + 1], atol=1e-12)
            assert torch.allclose(single.min_clearance(), batch.min_clearance()[i : i + 1], atol=1e-12)
        batch.reset(yumi.q_home)  # shrinking back to one world
        assert batch.q.shape == (1, 7) and batch.batch_size == 1


def test_kinematic_integrates_and_never_clamps(yumi):
    sim = KinematicSim(yumi, plate_and_ball(), dt=DT)
    q0 = yumi.q_home.expand(4, 7).clone()
    qdot = torch.linspace(-0.5, 0.5, 28, dtype=torch.float64).view(4, 7)
    sim.reset(q0)
    for _ in range(10):
        q = sim.step(qdot)
    assert torch.allclose(q, q0 + 10 * DT * qdot, atol=1e-12)

    start = yumi.q_home.clone()
    start[0] = yumi.q_upper[0] - 0.01
    push = torch.zeros(7, dtype=torch.float64)
    push[0] = 1.0
    sim.reset(start)
    with pytest.raises(JointLimitError, match="yumi_joint_1_r"):
        sim.step(push)
    assert torch.equal(sim.q[0], start)  # the violating step was not committed
    loose = KinematicSim(yumi, plate_and_ball(), dt=DT, on_limit="record")
    loose.reset(start)
    assert float(loose.step(push)[0]) == pytest.approx(float(start[0]) + DT)  # beyond the limit, unclamped
    assert float(loose.limit_excess[0]) == pytest.approx(DT - 0.01)


def test_gripper_follows_its_command(yumi):
    with BulletSim(yumi, plate_and_ball()) as sim:
        assert sim.gripper_joint_names == ["gripper_r_joint", "gripper_r_joint_m"]
        # Fingers start where Robot placed their collision spheres (open), so both sims see the same spheres.
        assert float(sim.gripper_opening()[0]) == pytest.approx(0.025, abs=1e-6)
        sim.set_gripper(0.01)
        for _ in range(100):
            sim.step(torch.zeros(7))
        assert float(sim.gripper_opening()[0]) == pytest.approx(0.01, abs=5e-4)
        with pytest.raises(ValueError, match="limits"):
            sim.set_gripper(0.05)


def test_scene_json_round_trip_matches_design(yumi, tmp_path):
    scene = tilted_world()
    scene.target = torch.tensor([0.45, -0.25, 0.2], dtype=torch.float64)
    path = scene.to_json(tmp_path / "scene.json", yumi)
    data = json.loads(path.read_text())

    assert set(data) == {"robot", "obstacles", "target"}
    assert set(data["robot"]) == {"name", "urdf", "base_position", "base_orientation", "joint_names", "ee_link",
                                  "tcp_offset", "off_chain_joint_positions"}
    assert data["robot"]["name"] == "yumi_right"
    # Package-relative, so it resolves after a wheel install too (not against the checkout).
    assert data["robot"]["urdf"] == {"package": "stess_torch", "resource": "assets/yumi/yumi_right.urdf"}
    assert resolve_urdf(data["robot"]["urdf"]).resolve() == yumi.urdf_path
    assert data["robot"]["joint_names"] == yumi.joint_names
    assert data["robot"]["ee_link"] == "gripper_r_tcp"
    assert data["robot"]["off_chain_joint_positions"] == {"gripper_r_joint": 0.025, "gripper_r_joint_m": 0.025}
    plate = next(o for o in data["obstacles"] if o["name"] == "plate")
    assert set(plate) == {"name", "type", "position", "orientation", "half_extents"} and plate["type"] == "box"
    ball = next(o for o in data["obstacles"] if o["name"] == "ball")
    assert set(ball) == {"name", "type", "position", "radius"}
    assert data["target"] == [0.45, -0.25, 0.2]

    back = Scene.from_json(path)
    assert back.robot_name == scene.robot_name and back.joint_names == yumi.joint_names
    assert back.base_position == pytest.approx(scene.base_position)
    assert back.base_orientation == pytest.approx(scene.base_orientation)
    assert list(back.obstacles) == list(scene.obstacles)
    x = torch.randn(200, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    for name, prim in scene.obstacles.items():
        assert torch.allclose(back.obstacles[name].signed_distance(x), prim.signed_distance(x), atol=1e-12)
    assert torch.equal(back.target, scene.target)
    again = back.to_dict(yumi)
    assert again["robot"] == data["robot"] and again["target"] == data["target"]
    for a, b in zip(again["obstacles"], data["obstacles"], strict=True):
        assert a.keys() == b.keys()
        for key in a:
            assert a[key] == (b[key] if isinstance(b[key], str) else pytest.approx(b[key], abs=1e-12))

    scene.extra = {"exp": "reach3d_avoid"}
    assert Scene.from_dict(scene.to_dict(yumi)).extra == {"exp": "reach3d_avoid"}


def test_scene_validation():
    with pytest.raises(ValueError, match=r"not unique: \['plate'\]"):
        Scene.from_dict({"robot": {"name": "yumi_right"}, "obstacles": [
            {"name": "plate", "type": "sphere", "position": [0, 0, 0], "radius": 0.1},
            {"name": "plate", "type": "sphere", "position": [1, 0, 0], "radius": 0.1}]})
    with pytest.raises(ValueError, match="unit quaternion"):
        Scene("yumi_right", base_orientation=[0, 0, 0, 2])
    with pytest.raises(ValueError, match="supported"):
        Scene("yumi_right", obstacles={"cup": "a cup"})
    with pytest.raises(ValueError, match="target"):
        Scene("yumi_right", target=[0, 0])
    auto = Scene("yumi_right", obstacles=[Sphere([0, 0, 0], 0.1), Sphere([1, 0, 0], 0.1), Box([0, 0, 0], [1, 1, 1])])
    assert list(auto.obstacles) == ["sphere_0", "sphere_1", "box_0"]


def test_render_shows_the_arm(yumi):
    with BulletSim(yumi, plate_and_ball()) as sim:
        img = sim.render(160, 120)
        assert img.shape == (120, 160, 3) and img.dtype == np.uint8
        assert img.reshape(-1, 3).std(axis=0).max() > 10
        q = yumi.q_home.clone()
        q[0] += 1.0
        sim.reset(q)
        moved = sim.render(160, 120)
        assert (np.abs(moved.astype(int) - img.astype(int)).sum(axis=2) > 30).mean() > 0.01  # the arm moved in view


@pytest.mark.parametrize("name", ["bullet", "kinematic"])
def test_errors_name_the_problem(yumi, name):
    sim = make_sim(name, yumi, plate_and_ball())
    try:
        assert isinstance(sim, Simulator)
        with pytest.raises(ValueError, match=r"qdot must have shape \(1, 7\) or \(7,\).*got \(3,\)"):
            sim.step(torch.zeros(3))
        sim.reset(yumi.q_home.expand(2, 7))
        with pytest.raises(ValueError, match=r"qdot must have shape \(2, 7\).*got \(7,\)"):
            sim.step(torch.zeros(7))
        with pytest.raises(ValueError, match=r"q0 must have shape \(B, 7\) or \(7,\).*got \(2, 3\)"):
            sim.reset(torch.zeros(2, 3))
        with pytest.raises(ValueError, match="finite"):
            sim.step(torch.full((2, 7), float("nan")))
    finally:
        sim.close()
    with pytest.raises(ValueError, match="unknown simulator 'mujoco'.*bullet.*kinematic"):
        make_sim("mujoco", yumi, plate_and_ball())
    # an unknown option (+sim.KEY=VALUE) is named, with the simulator's own options
    with pytest.raises(ValueError, match=rf"simulator '{name}': unknown option\(s\) \['solver_iters'\]; "
                                         r"its options are \['dt', .*'on_limit'"):
        make_sim(name, yumi, plate_and_ball(), solver_iters=10)
    with pytest.raises(ValueError, match="scene is for robot 'panda'"):
        make_sim(name, yumi, Scene("panda"))


def test_bullet_names_missing_joints(yumi):
    other = copy.copy(yumi)
    other.joint_names = yumi.joint_names[:6] + ["elbow_of_another_robot"]
    with pytest.raises(ValueError, match="elbow_of_another_robot"):
        BulletSim(other, plate_and_ball())


def test_two_bullet_sims_coexist(yumi):
    with BulletSim(yumi, plate_and_ball()) as a, BulletSim(yumi, free_space()) as b:
        assert float(b.min_clearance()[0]) > float(a.min_clearance()[0]) + 0.5
        a.step(torch.full((7,), 0.2))
        assert not torch.equal(a.q, b.q)


def test_bullet_holds_the_fingers_where_the_spheres_assume_them():
    """Reach scenes (no objects): wild joint-velocity reversals must not throw the Panda's fingers off the
    opening its collision spheres were placed at (at their 20 N URDF effort they moved by centimetres)."""
    robot = Robot.load("panda")
    with BulletSim(robot, Scene(robot.name), dt=0.01) as sim:
        sim.reset(robot.q_home.unsqueeze(0))
        start = sim.gripper_opening().item()
        worst = 0.0
        for t in range(60):
            sign = 1.0 if (t // 3) % 2 == 0 else -1.0       # full speed, reversed every 30 ms
            sim.step(sign * robot.qd_max.unsqueeze(0))
            worst = max(worst, abs(sim.gripper_opening().item() - start))
    assert start == pytest.approx(robot.off_chain_joint_positions["panda_finger_joint1"])
    assert worst < 1e-3, worst
