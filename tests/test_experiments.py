"""Reaching experiments: rewards by hand, safety under wild exploration, a short learning run."""

import math

import pytest
import torch
from hydra import compose, initialize_config_module

from stess_torch.experiments.reach import build_reach
from stess_torch.experiments.reward import grasp_reward, reach_rewards, returns
from stess_torch.experiments.rollout import ExploringCommand, rollout
from stess_torch.robot import Robot
from stess_torch.runs.factories import make_learner, make_policy
from stess_torch.runs.runner import ReachRunner
from stess_torch.sim import make_sim

CONF = "stess_torch.conf"   # the configs ship inside the package


def config(*overrides):
    with initialize_config_module(CONF, version_base="1.3"):
        return compose("config", overrides=list(overrides))


def test_reach_reward_matches_eq8_by_hand():
    qdot = torch.tensor([[[0.5, -0.5], [1.0, 0.0], [0.0, -2.0]]], dtype=torch.float64)  # (1,T=3,n=2)
    d = torch.tensor([0.1], dtype=torch.float64)
    r = reach_rewards(qdot, d, alpha1=0.1, alpha2=10.0)
    expected = [math.exp(-0.1 * 1.0), math.exp(-0.1 * 1.0), math.exp(-0.1 * 2.0 - 10.0 * 0.01)]
    assert r[0].tolist() == pytest.approx(expected)
    Q, R = returns(r, "reward_to_go")
    assert Q[0].tolist() == pytest.approx([sum(expected) / 3, sum(expected[1:]) / 3, expected[2] / 3])
    Q, R = returns(r, "episodic")
    assert R.item() == pytest.approx(expected[2] * sum(expected) / 3)
    assert torch.allclose(Q, R.expand(1, 3))
    with pytest.raises(ValueError, match="returns"):
        returns(r, "bogus")


def test_grasp_reward_matches_eq9_by_hand():
    d = torch.tensor([0.01, 0.01, 0.2], dtype=torch.float64)
    failed = torch.tensor([False, True, False])
    r = grasp_reward(d, failed, eta1=700.0, eta2=1.0)  # the paper's box values
    assert r.tolist() == pytest.approx([math.exp(-7.0), math.exp(-8.0), math.exp(-140.0)])


def test_reach_setups_have_the_papers_structure():
    robot = Robot.load("yumi_right")
    names = {}
    for exp in ("reach3d", "reach3d_avoid", "reach2d_plane"):
        setup = build_reach(config(f"exp={exp}").exp, robot)
        names[exp] = [t.name for lvl in setup.hierarchy.levels for t in lvl]
        # the straight line start -> target crosses the plate
        p0 = robot.kinematics(setup.q0.unsqueeze(0)).ee_position()[0]
        s = torch.linspace(0, 1, 200, dtype=torch.float64).unsqueeze(1)
        line = p0 + s * (setup.target - p0)
        assert (setup.scene.obstacles["plate"].signed_distance(line) < 0).any()
    assert names["reach3d"] == ["joint_limits", "move"]
    assert names["reach3d_avoid"] == ["joint_limits", "avoid_plate", "move"]
    assert names["reach2d_plane"] == ["joint_limits", "avoid_plate", "on_plane", "move"]
    plane_setup = build_reach(config("exp=reach2d_plane").exp, robot)
    assert plane_setup.kernel_centers.shape == (49, 2) and plane_setup.out_dim == 2
    # Exp 3's plane holds start and target
    p0 = robot.kinematics(plane_setup.q0.unsqueeze(0)).ee_position()[0]
    assert abs(plane_setup.plane.signed_distance(p0).item()) < 1e-12
    assert abs(plane_setup.plane.signed_distance(plane_setup.target).item()) < 1e-12


def wild_rollouts(exp: str, n: int, steps: int, gamma_scale: float = 1000.0):
    """n roll-outs of the initial, noise-only exploration with γ × gamma_scale in PyBullet."""
    cfg = config(f"exp={exp}")
    robot = Robot.load("yumi_right")
    setup = build_reach(cfg.exp, robot)
    policy = make_policy(cfg.policy, setup)
    cfg.exp.gamma = float(cfg.exp.gamma) * gamma_scale
    learner = make_learner(cfg.learner, cfg.exp, policy, seed=3)
    explorations = [learner.ask() for _ in range(n)]
    sim = make_sim("bullet", robot, setup.scene, dt=0.01)
    collided, min_clear = [], []
    try:
        for s in range(0, n, 50):
            chunk = explorations[s:s + 50]
            batch = rollout(setup, sim, ExploringCommand(policy, torch.stack([e.base for e in chunk]),
                                                     torch.stack([e.noise for e in chunk])), steps)
            collided.append(batch.collided)
            min_clear.append(batch.min_clearance)
            travelled = (batch.ee[:, -1] - batch.ee[:, 0]).norm(dim=1)
            assert travelled.median() > 0.05, "the exploration must actually move the arm"
    finally:
        sim.close()
    return torch.cat(collided), torch.cat(min_clear)


def test_wild_exploration_collides_without_avoidance_and_never_with_it():
    # Huge noise mostly drives the arm into its joint limits, so contact with the
    # small plate is rare but happens within 200 two-second roll-outs (seeded).
    collided, _ = wild_rollouts("reach3d", 200, 200)
    assert collided.any(), "Exp 1 (no avoidance) should hit the plate under this noise"
    for exp in ("reach3d_avoid", "reach2d_plane"):
        collided, min_clear = wild_rollouts(exp, 200, 200)
        assert not collided.any(), f"{exp}: {int(collided.sum())} of 200 roll-outs touched the plate"
        assert (min_clear > 0).all()


def test_short_learning_run_improves_the_return(tmp_path):
    cfg = config("exp=reach2d_plane", "sim=kinematic", "trials=1", "exp.rollouts=40", "progress=false")
    runner = ReachRunner(cfg, tmp_path)
    try:
        summary = runner.run()
    finally:
        runner.close()
    trial = runner.trials[0]
    first = sum(trial.returns[:15]) / 15  # the initial roll-outs around θ = 0
    last_eval = trial.eval_returns[-1][1]
    assert last_eval > first + 0.1, (first, last_eval)
    assert (tmp_path / "summary.json").exists() and (tmp_path / "trial_00" / "rollouts.npz").exists()
    assert summary["collision_trials"] == 0


def test_power_scales_exploration_of_learned_kernels_by_sigma():
    """With learned centers/widths, PoWER perturbs centers by explore_centers·σ², not by exp.gamma (m/s)."""
    cfg = config("exp=reach2d_plane", "policy.learn_centers=true", "policy.learn_widths=true",
                 "policy.explore_centers=0.04", "policy.explore_widths=0.02")
    setup = build_reach(cfg.exp, Robot.load("yumi_right"))
    policy = make_policy(cfg.policy, setup)
    learner = make_learner(cfg.learner, cfg.exp, policy, seed=0, cfg_policy=cfg.policy)
    N, D, d = policy.n_kernels, policy.out_dim, setup.kernel_centers.shape[1]
    assert [n for n, _ in policy.named_parameters()] == ["weights", "centers", "log_sigma"]
    weights, centers, widths = learner.gamma.split([N * D, N * d, N])
    assert torch.allclose(weights, torch.full((N * D,), float(cfg.exp.gamma), dtype=torch.float64))
    assert torch.allclose(centers, (0.04 * policy.sigma.pow(2)).repeat_interleave(d).to(torch.float64))
    assert torch.allclose(widths, torch.full((N,), 0.02, dtype=torch.float64))
