"""The analytic policy gradient: roll-out gradients against finite differences, and learning."""

from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_module

from stess_torch.experiments.reach import build_reach
from stess_torch.experiments.reward import reach_rewards, returns
from stess_torch.experiments.rollout import ModuleCommand, rollout
from stess_torch.learners import GradientLearner
from stess_torch.policies import RBFPolicy
from stess_torch.robot import Robot
from stess_torch.runs.config import load_exp
from stess_torch.runs.runner import TrialRunner
from stess_torch.sim.kinematic import KinematicSim

CONF = "stess_torch.conf"   # the configs ship inside the package


def compose_cfg(*overrides):
    with initialize_config_module(CONF, version_base="1.3"):
        return compose("config", overrides=list(overrides))


@pytest.fixture(scope="module")
def exp3():
    robot = Robot.load("yumi_right")
    setup = build_reach(load_exp("reach2d_plane"), robot, solver="daqp")
    return robot, setup


def _return(setup, sim, policy, steps):
    b = rollout(setup, sim, ModuleCommand([policy]), steps, batch=1, differentiable=True)
    d = (b.final_ee - setup.target).norm(dim=1)
    return returns(reach_rewards(b.qdot, d, 0.001, 10.0), "episodic")[1][0], b


def test_rollout_gradient_matches_finite_differences(exp3):
    """d R / d θ of a short Exp 3 roll-out (weights, centers and widths learned) vs central differences."""
    robot, setup = exp3
    sim = KinematicSim(robot, setup.scene, differentiable=True)
    policy = RBFPolicy(setup.kernel_centers, 2, learn_centers=True, learn_widths=True)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        policy.weights.normal_(0.0, 0.3, generator=g)
    R, b = _return(setup, sim, policy, 25)
    assert b.replay_error < 1e-8
    R.backward()
    grad = torch.cat([p.grad.reshape(-1) for p in policy.parameters()])
    theta = policy.get_flat()
    direction = torch.randn(theta.shape, dtype=torch.float64, generator=g)
    eps = 1e-6
    with torch.no_grad():
        policy.set_flat(theta + eps * direction)
        Rp, _ = _return(setup, sim, policy, 25)
        policy.set_flat(theta - eps * direction)
        Rm, _ = _return(setup, sim, policy, 25)
        policy.set_flat(theta)
    fd = float(Rp - Rm) / (2 * eps)
    an = float(grad @ direction)
    assert abs(fd) > 1e-4, "the check is void: R does not depend on θ along the direction"
    assert abs(fd - an) <= 1e-4 * abs(fd), (fd, an)


def test_gradient_learner_improves_the_return(exp3):
    robot, setup = exp3
    sim = KinematicSim(robot, setup.scene, differentiable=True)
    policy = RBFPolicy(setup.kernel_centers, 2)
    learner = GradientLearner(policy, lr=0.05)
    returns = []
    for _ in range(3):
        R, b = _return(setup, sim, policy, 40)
        assert not b.collided.any()
        returns.append(float(R.detach()))
        learner.step(-R, episodes=1)
    assert learner.n_rollouts == 3 and learner.n_updates == 3
    assert returns[-1] > returns[0] + 1e-3, returns
    assert policy.weights.abs().sum() > 0


def test_learned_kernels_move_with_both_learners(exp3):
    robot, setup = exp3
    sim = KinematicSim(robot, setup.scene, differentiable=True)
    policy = RBFPolicy(setup.kernel_centers, 2, learn_centers=True, learn_widths=True)
    c0, s0 = policy.centers.detach().clone(), policy.log_sigma.detach().clone()
    with torch.no_grad():
        policy.weights.fill_(0.1)
    learner = GradientLearner(policy, lr=0.01)
    R, _ = _return(setup, sim, policy, 20)
    learner.step(-R, episodes=1)
    assert not torch.equal(policy.centers.detach(), c0) and not torch.equal(policy.log_sigma.detach(), s0)
    # PoWER explores the same flat vector, centers and widths included.
    from stess_torch.learners import PoWER
    rates = policy.exploration_rates(0.3, centers=0.05, widths=0.01)
    P = policy.n_params
    assert rates.shape == (P,) and P == 49 * 2 + 49 * 2 + 49
    assert torch.allclose(rates[98:196], 0.05 * policy.sigma.repeat_interleave(2) ** 2)
    pw = PoWER(policy, gamma=rates, n_initial=1, seed=0)
    exp = pw.ask()
    assert exp.noise.shape == (P,)
    assert (exp.noise[49 * 2:] != 0).any(), "PoWER does not explore the kernels"
    # A center moves by a fraction of its σ, not by metres.
    assert (exp.noise[98:196].abs() < 2 * policy.sigma.repeat_interleave(2)).all()


def test_gradient_runner_writes_summary(tmp_path):
    cfg = compose_cfg("exp=reach2d_plane", "learner=gradient", "trials=2", "exp.rollouts=2", "exp.horizon_s=0.3",
                      "progress=false")
    runner = TrialRunner(cfg, tmp_path)
    s = runner.run()
    assert s["learner"] == "gradient" and s["sim"] == "kinematic" and len(s["trials"]) == 2
    assert all(t["rollouts"] == 2 and not t["collided"] for t in s["trials"])
    assert s["max_replay_error"] < 1e-6
    assert (tmp_path / "trial_00" / "rollouts.npz").is_file()


def test_gradient_learner_rejects_bad_settings(exp3):
    _, setup = exp3
    policy = RBFPolicy(setup.kernel_centers, 2)
    with pytest.raises(ValueError, match="optimizer"):
        GradientLearner(policy, optimizer="lbfgs2")
    with pytest.raises(ValueError, match="lr"):
        GradientLearner(policy, lr=-1.0)
    with pytest.raises(ValueError, match="no gradient"):
        GradientLearner(policy).step(torch.tensor(1.0), episodes=1)
