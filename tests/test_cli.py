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

    from stess_torch.runs.config import load_exp

    for name in ("reach2d_global", "reach3d_global", "reach2d_plane", "grasp_toy"):
        assert OmegaConf.to_container(load_exp(name)) == OmegaConf.to_container(config(f"exp={name}").exp)


def train_cli(*args, timeout=600):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout, check=False)


SHORT = ["sim=kinematic", "trials=1", "exp.rollouts=16", "progress=false"]


@pytest.mark.parametrize("override, key", [
    ("+exp.typo=1", "exp.typo"),       # Hydra would add it silently
    ("++exp.typo=1", "exp.typo"),
    ("+typo=1", "typo"),
    ("exp.typo=1", "exp.typo"),        # Hydra refuses it, in several lines with exit status 1
    ("~exp.typo", "exp.typo"),
])
def test_unknown_key_is_one_line_and_exit_2(override, key, tmp_path):
    res = train_cli(*SHORT, override, f"hydra.run.dir={tmp_path / 'run'}")
    assert res.returncode == 2, res.stdout + res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and lines[0].startswith(f"error: {override}: unknown key {key!r}"), res.stderr
    assert "Traceback" not in res.stderr + res.stdout
    assert not (tmp_path / "run").exists()   # refused before the run began


def test_unknown_key_in_one_job_of_a_sweep_is_refused_before_any_job_runs(tmp_path):
    # exp.episodes exists in reach2d_global only: the reach3d job would have failed (or run without it).
    res = train_cli("-m", "exp=reach2d_global,reach3d", "exp.episodes=4", *SHORT, f"hydra.sweep.dir={tmp_path}")
    assert res.returncode == 2, res.stdout + res.stderr
    assert "error: exp.episodes=4: unknown key 'exp.episodes' with exp=reach3d" in res.stderr
    assert not any(tmp_path.iterdir())


def test_existing_key_added_again_and_solver_options_pass_the_check():
    res = train_cli(*SHORT, "+exp.rollouts=3")
    assert res.returncode == 2 and "error: +exp.rollouts=3: 'exp.rollouts' is already in the config" in res.stderr
    # Backend options are +solver.KEY=VALUE by design (README): the backend names a bad one, not this check.
    res = train_cli(*SHORT, "solver=daqp", "+solver.iter_limit=500", "exp=reach2d_global", "exp.episodes=4",
                    "--cfg", "job")
    assert res.returncode == 0, res.stderr
    assert "iter_limit: 500" in res.stdout and "episodes: 4" in res.stdout
