"""The command line: exp files carry the settings they were measured with; unknown keys are refused."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module

ROOT = Path(__file__).resolve().parents[1]


def config(*overrides):
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))


def test_global_exps_select_their_learner_policy_and_sim():
    # README, "Global policies": the 90 % held-out figure came from these five overrides, three trials.
    cfg = config("exp=reach2d_global")
    assert (cfg.learner.name, cfg.policy.name, cfg.sim.name, cfg.trials) == ("gradient", "mlp", "kinematic", 3)
    assert (cfg.learner.lr, cfg.learner.lr_decay, cfg.learner.objective) == (0.005, 0.985, "log_return")
    assert cfg.exp.name == "reach2d_global" and cfg.exp.kernels.counts == [7, 7]   # still Exp 3's hierarchy
    cfg = config("exp=reach3d_global")
    assert (cfg.learner.name, cfg.policy.name, cfg.sim.name, cfg.trials, cfg.learner.lr) == (
        "gradient", "mlp", "kinematic", 1, 0.005)
    assert cfg.exp.avoidance and not cfg.exp.projection


def test_command_line_still_wins_over_the_exp_file():
    cfg = config("exp=reach2d_global", "learner.lr=0.02", "trials=5", "sim=bullet", "policy.hidden=[8]")
    assert (cfg.learner.lr, cfg.trials, cfg.sim.name, cfg.policy.hidden) == (0.02, 5, "bullet", [8])
    cfg = config("exp=reach2d_global", "learner=power", "policy=rbf")
    assert (cfg.learner.name, cfg.policy.name) == ("power", "rbf")


@pytest.mark.parametrize("name", ["reach3d", "reach3d_avoid", "reach2d_plane", "grasp_box", "grasp_toy"])
def test_paper_exps_keep_the_defaults_they_are_documented_with(name):
    # README: `train.py exp=NAME` alone is PoWER on the RBF policy in PyBullet, 10 trials.
    cfg = config(f"exp={name}")
    assert (cfg.learner.name, cfg.policy.name, cfg.sim.name, cfg.trials, cfg.exp.name) == (
        "power", "rbf", "bullet", 10, name)


def test_envs_load_the_same_exp_as_hydra():
    from omegaconf import OmegaConf

    from stess_torch.envs.config import load_exp

    for name in ("reach2d_global", "reach3d_global", "reach2d_plane", "grasp_toy"):
        assert OmegaConf.to_container(load_exp(name)) == OmegaConf.to_container(config(f"exp={name}").exp)
