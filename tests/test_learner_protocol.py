"""Every learner runs through the one trial runner: resume, workers, ee_link, CEM and a user's learner."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stess_torch.errors import ConfigError
from stess_torch.learners import CEM, GradientLearner
from stess_torch.runs.config import compose_config
from stess_torch.runs.run import run_experiment
from stess_torch.runs.runner import TrialRunner

ROOT = Path(__file__).resolve().parents[1]
# DAQP: bit-for-bit repeatable, so a resumed run must equal an uninterrupted one exactly.
SHORT = ["exp=reach2d_plane", "sim=kinematic", "solver=daqp", "exp.horizon_s=0.3", "progress=false", "workers=1"]


def without_wall(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "wall_time_s"}


class Interrupt(Exception):
    pass


class StopAfter:
    """A progress hook that interrupts the run after ``n`` learning roll-outs, like a kill between checkpoints."""

    def __init__(self, n: int):
        self.left = n

    def update(self, k: int = 1) -> None:
        self.left -= k
        if self.left <= 0:
            raise Interrupt


def assert_same_run(a: Path, b: Path, trials: int) -> None:
    assert without_wall(json.loads((a / "summary.json").read_text())) == \
        without_wall(json.loads((b / "summary.json").read_text()))
    for i in range(trials):
        x, y = np.load(a / f"trial_{i:02d}" / "rollouts.npz"), np.load(b / f"trial_{i:02d}" / "rollouts.npz")
        for key in x.files:
            assert np.array_equal(x[key], y[key]), (i, key)


# stop: learning roll-outs before the interruption, past the first checkpoint (CEM: 2 × 10 a generation).
@pytest.mark.parametrize("learner,stop", [(["learner=gradient", "learner.lr=0.02"], 13), (["learner=cem"], 25)],
                         ids=["gradient", "cem"])
def test_interrupted_run_resumes_to_the_uninterrupted_result(tmp_path, learner, stop):
    cfg = compose_config([*SHORT, "trials=2", "exp.rollouts=24", *learner])
    ref = TrialRunner(cfg, tmp_path / "ref")
    expected = ref.run()
    ref.close()
    cut = TrialRunner(cfg, tmp_path / "cut")
    with pytest.raises(Interrupt):
        cut.run(progress=StopAfter(stop))
    cut.close()
    assert not (tmp_path / "cut" / "summary.json").exists() and (tmp_path / "cut" / "checkpoint.pt").exists()
    again = TrialRunner(cfg, tmp_path / "cut")
    got = again.run(resume=True)
    again.close()
    assert without_wall(got) == without_wall(expected)
    assert_same_run(tmp_path / "cut", tmp_path / "ref", 2)


def test_gradient_trials_split_over_workers(tmp_path):
    """learner=gradient runs its trials in two processes like PoWER's; each trial computes the same."""
    args = [*SHORT[:-1], "trials=2", "exp.rollouts=4", "learner=gradient", "learner.lr=0.02",
            "learner.init_std=0.05"]
    one = run_experiment(compose_config([*args, "workers=1"]), tmp_path / "one")
    two = run_experiment(compose_config([*args, "workers=2"]), tmp_path / "two")
    for a, b in zip(one["trials"], two["trials"], strict=True):
        assert a["rollouts"] == b["rollouts"] and a["converged"] == b["converged"]
        assert a["final_distance"] == pytest.approx(b["final_distance"], abs=1e-9)
    assert two["learner"] == "gradient" and two["sim"] == "kinematic"


def test_gradient_learner_takes_robot_ee_link(tmp_path):
    cfg = compose_config([*SHORT, "trials=1", "exp.rollouts=2", "learner=gradient", "robot.ee_link=gripper_r_base"])
    runner = TrialRunner(cfg, tmp_path)
    try:
        assert runner.robot.ee_link == "gripper_r_base"
        assert isinstance(runner.trials[0].learner, GradientLearner)
    finally:
        runner.close()


def test_cem_is_a_plug_in_learner(tmp_path):
    cfg = compose_config([*SHORT, "trials=2", "exp.rollouts=30", "learner=cem"])
    summary = run_experiment(cfg, tmp_path)
    assert summary["learner"] == "cem" and summary["collision_trials"] == 0
    for t in summary["trials"]:
        assert t["rollouts"] % 10 == 0 or t["converged"], "whole generations of 10 unless converged"
        assert t["min_clearance"] > 0
    after = np.load(tmp_path / "trial_00" / "rollouts.npz")["eval_after"]
    assert list(after[:2]) == [10, 20], "the mean is evaluated after every generation"


@pytest.mark.parametrize("key,value", [("exp.rollouts", 0), ("exp.rollouts", -5), ("exp.n_initial", 0),
                                       ("trials", 0), ("exp.max_batch", 0)])
def test_counts_out_of_range_fail_at_once_naming_the_key(tmp_path, key, value):
    cfg = compose_config([*SHORT, f"{key}={value}"])
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        TrialRunner(cfg, tmp_path)


def test_cem_rejects_bad_settings():
    import torch

    from stess_torch.policies import RBFPolicy
    policy = RBFPolicy(torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], dtype=torch.float64), 2)
    with pytest.raises(ValueError, match="n_elite"):
        CEM(policy, 0.1, population=5, n_elite=6)
    with pytest.raises(ValueError, match="init_std"):
        CEM(policy, -1.0)


def test_custom_learner_example_runs_through_the_runner(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "06_custom_learner.py"), "--trials", "2",
                          "--rollouts", "30", "--out", str(tmp_path / "run")], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "collision trials 0" in out.stdout
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["learner"] == "hill_climb" and len(summary["trials"]) == 2
    assert all(t["rollouts"] > 0 for t in summary["trials"])
