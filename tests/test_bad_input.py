"""Bad input ends with one clear error naming the culprit; a NaN policy stops the arm and is recorded."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_module
from hydra.errors import ConfigCompositionException, MissingConfigException

from stess_torch.errors import ConfigError
from stess_torch.experiments.rollout import ExploringCommand, rollout
from stess_torch.runs.runner import ReachRunner

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["sim=kinematic", "trials=1", "exp.rollouts=17", "exp.horizon_s=0.1", "progress=false"]


def config(*overrides):
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))


def train_cli(*args):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600, check=False)


def test_unknown_experiment_names_it_and_lists_the_known_ones():
    with pytest.raises(MissingConfigException) as err:
        config("exp=reach4d")
    assert "Could not find 'exp/reach4d'" in str(err.value)
    assert "reach3d_avoid" in str(err.value.options)


def test_misspelled_key_names_the_full_key():
    with pytest.raises(ConfigCompositionException) as err:
        config("exp.rolouts=30")
    assert "exp.rolouts" in str(err.value)


def test_train_cli_prints_one_line_and_no_traceback():
    # One subprocess (they cost seconds): our ConfigError through the main wrapper. Hydra's own
    # errors (unknown experiment, misspelled key) print no traceback either, unless HYDRA_FULL_ERROR=1.
    res = train_cli(*SHORT, "robot.ee_link=yumi_link_8_r")
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "robot.ee_link='yumi_link_8_r': end_link: unknown link 'yumi_link_8_r'" in lines[0]
    assert "Traceback" not in res.stderr + res.stdout


def test_solver_options_reach_the_backend_and_unknown_ones_are_named(tmp_path):
    runner = ReachRunner(config(*SHORT, "+solver.guess_active_set=false", "+solver.max_iter=77"), tmp_path)
    try:
        backend = runner.setup.hierarchy.solver.backend
        assert backend.name == "proxsuite" and backend.guess_active_set is False
        assert backend.settings["max_iter"] == 77
    finally:
        runner.close()
    with pytest.raises(ConfigError, match=r"solver='proxsuite' with options \['eps_abz'\]: "
                                          r".*unknown settings \['eps_abz'\]"):
        ReachRunner(config(*SHORT, "+solver.eps_abz=1e-9"), tmp_path)
    with pytest.raises(ConfigError, match=r"solver='daqp' with options \['warm'\]: .*unknown settings \['warm'\]"):
        ReachRunner(config(*SHORT, "solver=daqp", "+solver.warm=false"), tmp_path)
    with pytest.raises(ConfigError, match=r"solver='daqp' with options \['compiled'\]: "
                                          r".*'compiled' is an option of the proxsuite backend only"):
        ReachRunner(config(*SHORT, "solver=daqp", "+solver.compiled=true"), tmp_path)


def test_bad_robot_link_lists_the_valid_links(tmp_path):
    with pytest.raises(ConfigError, match=r"valid links: .*'gripper_r_tcp'"):
        ReachRunner(config(*SHORT, "robot.ee_link=gripper"), tmp_path)


def test_obstacle_inside_the_arm_at_the_start_names_obstacle_and_link(tmp_path):
    # The plate centred on the gripper's start position (robot.q_home).
    cfg = config(*SHORT, "exp=reach3d_avoid", "exp.plate.center=[0.366,-0.312,0.342]")
    with pytest.raises(ConfigError, match=r"obstacle 'plate' overlaps the robot at the start configuration: "
                                          r"link 'gripper_r_\w+' is [\d.]+ mm inside it"):
        ReachRunner(cfg, tmp_path)
    # The experiment's own plate, between start and target, is accepted.
    ReachRunner(config(*SHORT, "exp=reach3d_avoid"), tmp_path).close()


def test_nan_from_the_policy_stops_that_arm_only(tmp_path):
    runner = ReachRunner(config(*SHORT, "exp=reach3d_avoid"), tmp_path)
    try:
        learner, setup = runner.trials[0].learner, runner.setup
        ex = [learner.ask() for _ in range(3)]
        base = torch.stack([e.base for e in ex])
        noise = torch.stack([e.noise for e in ex])
        noise[1, :] = float("nan")
        batch = rollout(setup, runner.sim, ExploringCommand(runner.template, base, noise), 30)
        clean = rollout(setup, runner.sim, ExploringCommand(runner.template, base[[0, 2]], noise[[0, 2]]), 30)
    finally:
        runner.close()
    assert batch.nan_step.tolist() == [-1, 0, -1]
    assert (batch.qdot[1] == 0).all() and (batch.q[1] == setup.q0).all()
    assert (batch.qdot[[0, 2]].abs().sum(dim=(1, 2)) > 0).all()
    # The other arms move as they would without the stopped one (up to the solver's tolerance).
    assert torch.allclose(batch.q[[0, 2]], clean.q, atol=1e-9, rtol=0)
    assert (clean.nan_step == -1).all()


def test_nan_policy_run_finishes_and_records_it(tmp_path):
    runner = ReachRunner(config(*SHORT, "policy=mlp", "policy.output_scale=nan"), tmp_path)
    try:
        summary = runner.run()
    finally:
        runner.close()
    trial = summary["trials"][0]
    assert trial["nan_rollouts"] >= 17 and trial["first_nan_rollout"] == 0 and summary["nan_trials"] == 1
    assert trial["rollouts"] == 17 and not trial["collided"]
    assert json.loads((tmp_path / "summary.json").read_text())["nan_trials"] == 1


@pytest.mark.skipif(torch.cuda.is_available(), reason="the message is for machines without a GPU")
def test_cuda_without_a_gpu_says_so(tmp_path):
    with pytest.raises(ConfigError, match=r"device='cuda' but torch finds no CUDA GPU"):
        ReachRunner(config(*SHORT, "device=cuda"), tmp_path)
