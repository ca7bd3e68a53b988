"""Gymnasium environments: the checker, and safety under random (and adversarial) actions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import stess_torch.envs  # noqa: F401  (registers the environments)


@pytest.mark.parametrize("env_id", ["stess_torch/ReachAvoid-v0", "stess_torch/ReachPlane-v0",
                                    "stess_torch/ReachAvoidRandom-v0", "stess_torch/GraspBox-v0"])
def test_env_passes_checker(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_random_actions_never_collide():
    """Random commands, biased to drive the hand straight through the plate: the clearance holds."""
    env = gym.make("stess_torch/ReachAvoid-v0")
    u = env.unwrapped
    rng = np.random.default_rng(0)
    towards = (u.target_world - u.setup.robot.kinematics(u.setup.q0[None]).ee_position()[0]).numpy()
    towards = towards / np.linalg.norm(towards) * float(u.action_space.high[0])
    closest = np.inf
    for ep in range(2):
        env.reset(seed=ep)
        for _ in range(200):
            noise = rng.uniform(-1, 1, 3) * u.action_space.high
            a = towards + 0.2 * noise if ep == 0 else noise
            _, _, term, trunc, info = env.step(a.astype(np.float32))
            assert not info["collided"], info
            assert info["min_clearance"] >= 0.0
            closest = min(closest, info["min_clearance"])
            if term or trunc:
                break
    assert closest < 0.02, f"the arm never came near the plate (closest {closest:.3f} m): the test proves nothing"
    env.close()


@pytest.mark.parametrize("env_id", ["stess_torch/ReachAvoid-v0", "stess_torch/ReachPlane-v0"])
def test_one_fk_pass_per_step_changes_nothing(env_id):
    """The env's FK at the new q feeds its observation, the clearance and the next control step: the
    same episode with that reuse cut (the hierarchy's own FK, a fresh clearance) is equal bit for bit."""
    reuse, fresh = gym.make(env_id).unwrapped, gym.make(env_id).unwrapped
    reuse.reset(seed=0), fresh.reset(seed=0)
    rng = np.random.default_rng(4)
    for _ in range(40):
        a = rng.uniform(-1, 1, reuse.action_space.shape).astype(np.float32) * reuse.action_space.high
        fresh._kin = None   # the control step then runs its own FK pass
        got, want = reuse.step(a), fresh.step(a)
        assert np.array_equal(got[0], want[0]) and got[1] == want[1]
        centers = fresh.robot.kinematics(fresh._q).sphere_centers()
        clear = min(float(c[0]) for c in fresh.sim.clearances_of(centers).values())
        assert got[4]["min_clearance"] == clear
    reuse.close(), fresh.close()


def test_env_rejects_bad_action():
    env = gym.make("stess_torch/ReachPlane-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.unwrapped.step(np.array([np.nan, 0.0]))
    env.close()


def test_grasp_env_reports_the_safe_rl_cost():
    """GraspBox carries cost / cost_clearance as the reach envs do: 0 while the table margin holds,
    1 with the margin's deficit once the margin is raised above the clearance."""
    env = gym.make("stess_torch/GraspBox-v0").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for k in range(20):
        if k == 10:
            env.cost.margin = 10.0   # every clearance is now inside the margin
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32) * env.action_space.high
        _, _, term, _, info = env.step(a)
        clear = float(env.sim.min_clearance()[0])
        if k < 10:
            assert info["cost"] == 0.0 and info["cost_clearance"] == 0.0 and clear >= 0.01, (k, info)
        else:
            assert info["cost"] == 1.0 and info["cost_clearance"] == pytest.approx(10.0 - clear, abs=1e-12)
        assert not term
    env.close()
