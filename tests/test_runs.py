"""The run machinery apart from the experiments: its kinds registry, its one config loader, its imports."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from stess_torch.errors import ConfigError, InputError
from stess_torch.experiments.reach import build_reach, reach_score
from stess_torch.runs import ExperimentKind, TrialRunner, compose_config, experiment_kind, load_exp, register_kind
from stess_torch.runs.kinds import KINDS

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["exp=reach2d_plane", "sim=kinematic", "solver=daqp", "exp.horizon_s=0.3", "progress=false", "workers=1",
         "trials=1", "exp.rollouts=2"]


def test_the_machinery_imports_no_experiment_until_a_run_asks():
    code = ("import sys, stess_torch.runs, stess_torch.cli.train; "
            "print(sorted(m for m in sys.modules if m.startswith('stess_torch.experiments.')))")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    # The roll-out loop is kind-agnostic; reach, grasp, global reach come through the registry only.
    assert done.stdout.strip().splitlines()[-1] == "['stess_torch.experiments.rollout']", done.stdout


def test_the_runner_builds_and_scores_with_the_kind_it_is_given(tmp_path):
    calls = []

    def build(exp, robot, solver, damping):
        calls.append("build")
        return build_reach(exp, robot, solver=solver, damping=damping)

    def score(setup, exp, batch):
        calls.append("score")
        return reach_score(setup, exp, batch)

    cfg = compose_config([*SHORT, "checkpoint=false"])
    runner = TrialRunner(cfg, tmp_path, kind=ExperimentKind(build, score, TrialRunner))
    try:
        summary = runner.run()
    finally:
        runner.close()
    assert calls[0] == "build" and calls.count("build") == 1 and "score" in calls
    assert summary["trials"][0]["rollouts"] >= 1


def test_a_registered_kind_is_what_exp_kind_runs():
    register_kind("mine", build="stess_torch.experiments.reach:build_reach", score=reach_score)
    try:
        kind = experiment_kind("mine")
        assert kind.build is build_reach and kind.score is reach_score and kind.runner is TrialRunner
    finally:
        del KINDS["mine"]
    assert experiment_kind("reach").build is build_reach   # the default kind: a config without exp.kind
    with pytest.raises(ConfigError, match="exp.kind 'nope' has no runner; available"):
        experiment_kind("nope")


def test_load_exp_is_the_exp_of_the_composed_run_config_and_takes_new_keys():
    exp = load_exp("reach3d_avoid", {"rollouts": 7, "not_a_key_yet": 1})
    full = OmegaConf.to_container(compose_config(["exp=reach3d_avoid"]).exp)
    assert OmegaConf.to_container(exp) == {**full, "rollouts": 7, "not_a_key_yet": 1}
    with pytest.raises(InputError, match="unknown exp 'reach4d'; available"):
        load_exp("reach4d")


def test_load_exp_inside_a_hydra_app_leaves_the_app_its_hydra():
    """An environment built inside a Hydra app (stess-train-rl) composes its exp and hands Hydra back."""
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        outer = GlobalHydra.instance().hydra
        assert load_exp("reach2d_plane").name == "reach2d_plane"
        assert GlobalHydra.instance().hydra is outer
        assert compose("config", overrides=["exp=reach3d"]).exp.name == "reach3d"
