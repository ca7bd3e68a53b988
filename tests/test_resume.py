"""A run killed with SIGKILL mid-trial and resumed ends exactly as an uninterrupted run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module

from stess_torch.errors import ConfigError
from stess_torch.runs.checkpoint import CHECKPOINT, LOGS, Checkpointer, load_run_file
from stess_torch.runs.run import run_experiment
from stess_torch.runs.runner import ReachRunner

ROOT = Path(__file__).resolve().parents[1]
# DAQP: bit-for-bit repeatable. ProxSuite is not (two identical cold solves can differ by ~1e-9,
# which the closed loop can amplify by switching the most active kernel), so with it a resumed
# run matches an uninterrupted one only as closely as two uninterrupted runs match each other.
ARGS = ["exp=reach2d_plane", "sim=kinematic", "solver=daqp", "trials=2", "workers=1", "exp.rollouts=30",
        "exp.horizon_s=0.3", "progress=false"]


def config(*overrides):
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))


def train(*args, **kw):
    env = dict(os.environ, PYTHONPATH=str(ROOT), HYDRA_FULL_ERROR="0")
    return subprocess.Popen([sys.executable, str(ROOT / "scripts" / "train.py"), *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)


def iterations_done(run_dir: Path) -> int:
    try:
        state = load_run_file(run_dir / CHECKPOINT)
    except Exception:  # noqa: BLE001 - not written yet, or being renamed into place
        return 0
    return -1 if state["finished"] else state["iteration"]


def without_wall(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "wall_time_s"}


def test_killed_run_resumes_to_the_uninterrupted_result(tmp_path):
    killed = tmp_path / "killed"
    proc = train(*ARGS, f"hydra.run.dir={killed}")
    deadline = time.monotonic() + 600   # generous: another job may share both cores
    while iterations_done(killed) < 4:   # iteration 1 is the initial roll-outs; 4: some updates done
        assert proc.poll() is None, f"train.py ended before it could be killed:\n{proc.stdout.read()}"
        assert time.monotonic() < deadline, "no checkpoint within 600 s"
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = iterations_done(killed)
    assert done > 0 and not (killed / "summary.json").exists(), "the run must be killed mid-trial"

    # Meanwhile, the same run uninterrupted, in this process.
    ref = tmp_path / "ref"
    expected = run_experiment(config(*ARGS), ref)

    resumed = train(f"resume={killed}", "progress=false")
    out, _ = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, out
    got = json.loads((killed / "summary.json").read_text())
    assert without_wall(got) == without_wall(expected)
    for trial in ("trial_00", "trial_01"):
        a, b = np.load(killed / trial / "rollouts.npz"), np.load(ref / trial / "rollouts.npz")
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:   # every roll-out, none lost, none repeated
            assert np.array_equal(a[key], b[key]), (trial, key, a[key].shape, b[key].shape)
    assert not (killed / LOGS).exists(), "a finished run keeps no per-iteration logs"
    # The killed session's TensorBoard file is kept; the resumed one appends its own.
    assert len(list((killed / "tb" / "trial_00").iterdir())) == 2


def test_resume_refuses_a_changed_config(tmp_path):
    runner = ReachRunner(config(*ARGS[:-2], "exp.rollouts=16", "exp.horizon_s=0.1", "progress=false"), tmp_path)
    try:
        runner.run()
    finally:
        runner.close()
    other = ReachRunner(config(*ARGS[:-2], "exp.rollouts=20", "exp.horizon_s=0.1", "progress=false"), tmp_path)
    try:
        with pytest.raises(ConfigError, match=r"exp\.rollouts: run has 16, given 20"):
            other.run(resume=True)
    finally:
        other.close()


def test_checkpoint_restores_trials_and_ignores_logs_after_it(tmp_path):
    cfg = config(*ARGS[:-2], "exp.rollouts=18", "exp.horizon_s=0.1", "progress=false")
    runner = ReachRunner(cfg, tmp_path)
    try:
        live = list(runner.trials)
        ck = runner.checkpointer
        for it in (1, 2):
            runner._iterate([t for t in live if not t.done], 18, {}, None)
            ck.save(it, runner.trials, {}, {}, 0.0)
        expected = [(t.learner.n_rollouts, list(t.returns), t.learner.theta.clone()) for t in runner.trials]
        runner._iterate([t for t in live if not t.done], 18, {}, None)
        (tmp_path / LOGS / "iter_000003.pt").write_bytes((tmp_path / LOGS / "iter_000002.pt").read_bytes())
    finally:
        runner.close()
    fresh = ReachRunner(cfg, tmp_path)
    try:
        state = Checkpointer(tmp_path).load(fresh.trials)
        assert state["iteration"] == 2
        for t, (n, returns, theta) in zip(fresh.trials, expected, strict=True):
            assert t.learner.n_rollouts == n == len(t.q) and t.returns == returns
            assert torch.equal(t.learner.theta, theta) and torch.equal(t.policy.get_flat(), theta)
    finally:
        fresh.close()
