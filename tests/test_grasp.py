"""Grasp envelopes and the grasp experiment (paper sec. III-B): tasks, objects, scripted grasps, eq. 9."""

import math
from types import SimpleNamespace

import pytest
import torch
from hydra import compose, initialize_config_module

from stess_torch.experiments.grasp import GraspRunner, build_grasp, grasp_score, pose_controller
from stess_torch.experiments.grasping import GraspPhase
from stess_torch.experiments.rollout import ExploringCommand, rollout
from stess_torch.geometry import Box, Cylinder
from stess_torch.policies import RBFPolicy
from stess_torch.robot import Robot
from stess_torch.sim import BulletSim, KinematicSim, Scene
from stess_torch.sim.scene import SceneObject, yaw_quaternion
from stess_torch.tasks import CylinderTangentCoordinates

CONF = "stess_torch.conf"   # the configs ship inside the package
DT = 0.01


def exp_cfg(name, *overrides):
    with initialize_config_module(CONF, version_base="1.3"):
        return compose("config", overrides=[f"exp={name}", *overrides])


@pytest.fixture(scope="module")
def yumi():
    return Robot.load("yumi_right")


@pytest.fixture(scope="module")
def box_cfg():
    return exp_cfg("grasp_box")


@pytest.fixture(scope="module")
def toy_cfg():
    return exp_cfg("grasp_toy")


# ---------------------------------------------------------------- the tangent-space task
def test_cylinder_tangent_rows_match_finite_differences_and_the_tangent_directions(yumi):
    cyl = Cylinder([0.45, -0.15, 0.0], [0.0, 0.0, 1.0], 0.12)
    task = CylinderTangentCoordinates(cyl, ref_dir=(1.0, 0.0, 0.0), axial=True)
    g = torch.Generator().manual_seed(3)
    q = yumi.q_home + 0.3 * (torch.rand(4, 7, generator=g, dtype=torch.float64) - 0.5)
    rows = task.compute(yumi.kinematics(q))
    assert rows.e.shape == (4, 2) and rows.J.shape == (4, 2, 7)
    h = 1e-6
    for j in range(7):
        dq = torch.zeros(7, dtype=torch.float64)
        dq[j] = h
        fd = (task.compute(yumi.kinematics(q + dq)).e - task.compute(yumi.kinematics(q - dq)).e) / (2 * h)
        assert torch.allclose(fd, rows.J[:, :, j], atol=1e-6)
    # Independent reference: e_0 = R·atan2(y − cy, x − cx), e_1 = z; J_0 = (R/ρ)·(−sin φ, cos φ, 0)ᵀ J_p.
    kin = yumi.kinematics(q)
    p, Jp = kin.ee_position(), kin.ee_jacobian()
    dx, dy = p[:, 0] - 0.45, p[:, 1] + 0.15
    phi, rho = torch.atan2(dy, dx), torch.hypot(dx, dy)
    assert torch.allclose(rows.e[:, 0], 0.12 * phi) and torch.allclose(rows.e[:, 1], p[:, 2])
    t = torch.stack([-torch.sin(phi), torch.cos(phi), torch.zeros_like(phi)], 1)
    assert torch.allclose(rows.J[:, 0], (0.12 / rho).unsqueeze(1) * (t.unsqueeze(1) @ Jp).squeeze(1))
    assert torch.allclose(rows.J[:, 1], Jp[:, 2])
    with pytest.raises(ValueError, match="parallel"):
        CylinderTangentCoordinates(cyl, ref_dir=(0.0, 0.0, 2.0))


# ---------------------------------------------------------------- envelope under exploration
@pytest.mark.parametrize("name", ["grasp_toy", "grasp_box"])
def test_envelope_holds_along_roll_outs_with_large_exploration_noise(yumi, name):
    cfg = exp_cfg(name)
    setup = build_grasp(cfg.exp, yumi, solver="daqp")
    policy = RBFPolicy(setup.kernel_centers, setup.out_dim)
    B = 4
    g = torch.Generator().manual_seed(0)
    # 0.1 m/s per kernel: ~4x the paper's largest exploration std (sqrt 0.001), both signs.
    noise = 0.1 * torch.randn(B, policy.n_params, generator=g, dtype=torch.float64)
    sim = KinematicSim(yumi, setup.scene, dt=DT, on_limit="record")
    batch = rollout(setup, sim, ExploringCommand(policy, torch.zeros_like(noise), noise), 300)
    settled = batch.q[:, 200:].reshape(-1, 7)  # after 2 s the gripper has converged onto the envelope
    kin = yumi.kinematics(settled)
    env = setup.envelope
    vertical = kin.axis(yumi.ee_link, list(env.vertical_axis))
    assert vertical[:, 2].min() > math.cos(math.radians(2.0))
    p = kin.ee_position()
    rho = (p[:, :2] - setup.outer.point[:2]).norm(dim=1)
    assert (rho - setup.outer.radius).abs().max() < 2e-3
    approach = kin.axis(yumi.ee_link, list(env.approach_axis))
    to_axis = torch.cat([setup.outer.point[:2] - p[:, :2], torch.zeros_like(p[:, :1])], 1)
    cos = (approach * to_axis).sum(1) / to_axis.norm(dim=1)
    assert cos.min() > math.cos(math.radians(2.0))
    if setup.axial:
        lo, hi = env.planes
        assert p[:, 2].min() > lo - 2e-3 and p[:, 2].max() < hi + 2e-3
    else:
        assert (p[:, 2] - env.plane_height).abs().max() < 3e-3
    # The exploration did move the gripper around: the roll-outs end at different angles.
    angles = setup.hierarchy.task("move").definition.angle(batch.final_ee)
    assert angles.max() - angles.min() > math.radians(5)
    assert (batch.min_clearance > 0).all()   # the arm stays above the table


# ---------------------------------------------------------------- objects and scripted grasps
def scripted_grasp(yumi, cfg, angles, heights=None):
    setup = build_grasp(cfg.exp, yumi, solver="daqp")
    setup.policy_slot.set_policy(pose_controller(setup, angles, heights))
    B = len(angles)
    with BulletSim(yumi, setup.scene, dt=DT) as sim:
        q = sim.reset(setup.q0.expand(B, 7).clone())
        for _ in range(250):
            q = sim.step(setup.hierarchy(q))
        d = setup.principal.distance(yumi.kinematics(q).ee_position())
        out = GraspPhase(setup, cfg.exp.grasp, DT, solver="daqp").run(sim, q)
        # The next roll-out starts from the start pose again: object back in place, fingers open.
        sim.reset(setup.q0.expand(B, 7).clone())
        back = sim.object_positions()[setup.object_name]
        opening = sim.gripper_opening()
    obj = setup.scene.objects[setup.object_name]
    assert torch.allclose(back, torch.tensor(obj.position, dtype=torch.float64).expand(B, 3), atol=1e-9)
    assert torch.allclose(opening, torch.full((B,), 0.025, dtype=torch.float64), atol=1e-9)
    return out, d


def test_scripted_toy_grasp_succeeds_at_its_arm_and_fails_at_a_bad_height(yumi, toy_cfg):
    yaw = float(toy_cfg.exp.object.yaw_deg)
    out, d = scripted_grasp(yumi, toy_cfg, [yaw, yaw], [0.075, 0.12])
    assert d[0] < 5e-3 and d[1] > 0.04       # on v, then 4.5 cm above it
    assert out.success.tolist() == [True, False]
    assert out.opening[0] > 0.01 and out.rise[0] > 0.04   # fingers on the arm, toy lifted
    assert out.opening[1] < toy_cfg.exp.grasp.success_opening  # closed on nothing: the empty-grasp test
    assert (out.min_clearance > 0).all()


def test_scripted_box_grasp_succeeds_on_its_short_side_and_fails_beside_it(yumi, box_cfg):
    yaw = float(box_cfg.exp.object.yaw_deg)
    out, _ = scripted_grasp(yumi, box_cfg, [yaw, yaw + 30.0])
    assert out.success.tolist() == [True, False]
    assert out.rise[0] > 0.04 and out.rise[1].abs() < 0.01


def test_scene_objects_round_trip_through_scene_json(yumi, tmp_path, toy_cfg):
    setup = build_grasp(toy_cfg.exp, yumi)
    path = setup.scene.to_json(tmp_path / "scene.json", yumi)
    back = Scene.from_json(path)
    a, b = setup.scene.objects["toy"], back.objects["toy"]
    assert set(a.parts) == set(b.parts) == {"body", "head", "arm_front", "arm_back"}
    assert a.position == b.position and a.orientation == pytest.approx(b.orientation)
    assert b.no_contact_links == ("gripper_r_base",) and b.mass == a.mass
    assert torch.allclose(a.parts["arm_front"].half_extents, b.parts["arm_front"].half_extents)
    assert set(back.obstacles) == {"table"}
    with pytest.raises(ValueError, match="part 'p'"):
        SceneObject({"p": Cylinder([0, 0, 0], [0, 0, 1], 0.1)})
    with pytest.raises(ValueError, match="no_contact_links"):
        bad = Scene(yumi.name, objects={"o": SceneObject({"b": Box([0, 0, 0.05], [0.02, 0.02, 0.02])},
                                                         (0.4, -0.2, 0.0), yaw_quaternion(0), 0.1, 1.0,
                                                         ("no_such_link",))})
        BulletSim(yumi, bad)


def test_bad_grasp_config_names_the_key(yumi):
    cfg = exp_cfg("grasp_box", "exp.envelope.inner_radius=0.2")
    with pytest.raises(ValueError, match="inner_radius"):
        build_grasp(cfg.exp, yumi)
    cfg = exp_cfg("grasp_box", "exp.kernels.counts=[4,4]")
    with pytest.raises(ValueError, match="exp.kernels.counts"):
        build_grasp(cfg.exp, yumi)


# ---------------------------------------------------------------- reward eq. 9
def test_reward_matches_eq9_on_hand_made_cases(yumi, box_cfg, toy_cfg):
    for cfg in (box_cfg, toy_cfg):
        setup = build_grasp(cfg.exp, yumi)
        v = setup.principal
        side = torch.linalg.cross(v.direction, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
        ee = torch.stack([v.point + 0.1 * v.direction,               # on v: d = 0
                          v.point + 0.01 * side,                     # 1 cm beside v
                          v.point - 0.05 * v.direction + torch.tensor([0.0, 0.0, 0.02], dtype=torch.float64)])
        success = torch.tensor([True, False, True])
        batch = SimpleNamespace(final_ee=ee, q=torch.zeros(3, 5, 7),
                                grasp=SimpleNamespace(success=success))
        d, Q, R, ok = grasp_score(setup, cfg.exp, batch)
        eta1, eta2 = float(cfg.exp.reward.eta1), float(cfg.exp.reward.eta2)
        assert d.tolist() == pytest.approx([0.0, 0.01, 0.02], abs=1e-12)
        expected = [1.0, math.exp(-eta1 * 0.01 - eta2), math.exp(-eta1 * 0.02)]
        assert R.tolist() == pytest.approx(expected, rel=1e-12)
        assert torch.equal(Q, R.unsqueeze(1).expand(3, 5))   # terminal-only reward: reward-to-go = R
        assert ok.tolist() == [True, False, True]
    assert (box_cfg.exp.reward.eta1, box_cfg.exp.reward.eta2) == (700.0, 1.0)   # the paper's η
    assert (toy_cfg.exp.reward.eta1, toy_cfg.exp.reward.eta2) == (7.0, 1.5)


def test_grasp_runner_needs_pybullet(box_cfg, tmp_path):
    cfg = exp_cfg("grasp_box", "sim=kinematic")
    with pytest.raises(ValueError, match="sim=bullet"):
        GraspRunner(cfg, tmp_path)


def test_grasp_runner_runs_the_protocol_and_writes_the_run_directory(tmp_path):
    import json

    import numpy as np

    cfg = exp_cfg("grasp_box", "trials=1", "exp.rollouts=9", "exp.horizon_s=1.5", "progress=false")
    runner = GraspRunner(cfg, tmp_path)
    try:
        summary = runner.run()
    finally:
        runner.close()
    trial = summary["trials"][0]
    assert trial["rollouts"] == 9 and summary["kernel_counts"] == [11]
    assert trial["min_clearance"] > 0 and summary["collision_trials"] == 0
    assert trial["max_safety_slack"] < 1e-3          # joint limits and table clearance held throughout
    data = np.load(tmp_path / "trial_00" / "rollouts.npz")
    assert data["q"].shape == (9, 150, 7) and data["eval_q"].shape[0] == 1
    # eq. 9 returns lie in (0, 1]; in 1.5 s no roll-out gets round to the short side: all carry e^-η2.
    assert ((data["R"] > 0) & (data["R"] <= math.exp(-1.0))).all()
    scene = json.loads((tmp_path / "scene.json").read_text())
    assert [o["name"] for o in scene["objects"]] == ["box"] and scene["obstacles"][0]["name"] == "table"
