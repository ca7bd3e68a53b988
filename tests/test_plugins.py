"""Plug-ins of the trial runner (a policy, a learner) and the bad input around a run: each a one-line error
naming the key, file or argument, exit 2 (or 130 for Ctrl-C) from the command line, and no run folder left."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

import stess_torch as st
from stess_torch.runs.config import compose_config
from stess_torch.runs.outputs import read_summary
from stess_torch.runs.run import run_experiment
from stess_torch.runs.runner import TrialRunner

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["exp=reach2d_plane", "sim=kinematic", "solver=daqp", "exp.horizon_s=0.2", "progress=false", "workers=1",
         "trials=1"]


def lines(stderr: str) -> list[str]:
    """What we printed: PyBullet's own banner ("pybullet build time: ...") aside."""
    return [ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith("pybullet build time")]


def train_cli(*args: str, **kw) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600, check=False, **kw)


class Doubler(nn.Module):
    """y = W x, W zero at the start: a plain module with no stess_torch base class."""

    def __init__(self, d: int, D: int):
        super().__init__()
        self.W = nn.Parameter(torch.zeros(D, d, dtype=torch.float64))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x @ self.W.T


def test_a_registered_module_is_the_run_policy_and_its_name_is_recorded(tmp_path):
    st.register_policy("doubler", lambda cp, setup, seed: Doubler(setup.kernel_centers.shape[1], setup.out_dim))
    cfg = compose_config([*SHORT, "exp.rollouts=17"])
    cfg.policy = OmegaConf.create({"name": "doubler"})
    runner = TrialRunner(cfg, tmp_path)
    try:
        policy = runner.trials[0].policy
        assert isinstance(policy, st.ModulePolicy) and isinstance(policy.module, Doubler)
        assert policy.n_params == 2 * 2   # reach2d_plane: 2-D states, 2-D velocities
        summary = runner.run()
    finally:
        runner.close()
    assert summary["policy"] == "doubler" == json.loads((tmp_path / "summary.json").read_text())["policy"]
    saved = torch.load(tmp_path / "trial_00" / "policy.pt", weights_only=True)
    assert saved["policy_cfg"]["name"] == "doubler" and set(saved["policy"]) == {"module.W"}
    # TrialRunner.run writes what run_experiment writes
    for name in ("tb/trial_00", "config.yaml", "returns.png", "scene.json"):
        assert (tmp_path / name).exists(), name


def test_unregistered_or_wrong_policies_are_named(tmp_path):
    cfg = compose_config([*SHORT, "exp.rollouts=17"])
    cfg.policy = OmegaConf.create({"name": "nowhere"})
    with pytest.raises(st.ConfigError, match=r"policy.name='nowhere' is not registered in this process.*"
                                             r"stess_torch.register_policy\('nowhere', builder\)"):
        TrialRunner(cfg, tmp_path)
    st.register_policy("not_a_module", lambda cp, setup, seed: 3.0)
    cfg.policy = OmegaConf.create({"name": "not_a_module"})
    with pytest.raises(st.InputError, match="its builder returned a float, not a Policy or nn.Module"):
        TrialRunner(cfg, tmp_path)
    with pytest.raises(st.InputError, match="builder must be callable"):
        st.register_policy("x", "not callable")
    wide = st.ModulePolicy(nn.Linear(2, 3, dtype=torch.float64), 2, 2)
    with pytest.raises(st.InputError, match=r"maps states \(1, 2\) to \(1, 3\), expected \(1, 2\)"):
        wide(torch.zeros(1, 2, dtype=torch.float64))


def test_a_learner_without_the_counters_the_runner_reads_is_named(tmp_path):
    class Forgetful(st.Learner):
        name = "forgetful"

        def __init__(self, policy):
            self.policy = policy

        def propose(self, n):
            return [st.Proposal(self.policy.get_flat())]

        def update(self, proposal, outcome):
            return False

        def state_dict(self):
            return {}

        def load_state_dict(self, state):
            pass

    st.register_learner("forgetful", lambda cl, exp, policy, seed, cp: Forgetful(policy))
    cfg = compose_config([*SHORT, "exp.rollouts=17"])
    cfg.learner = OmegaConf.create({"name": "forgetful"})
    with pytest.raises(st.InputError, match=r"learner 'forgetful' \(Forgetful\): the runner reads its counter "
                                            r"n_rollouts .*set self.n_rollouts = 0 in __init__"):
        TrialRunner(cfg, tmp_path)


def test_an_unregistered_learner_or_a_bad_registration_is_named(tmp_path):
    cfg = compose_config([*SHORT, "exp.rollouts=17"])
    cfg.learner = OmegaConf.create({"name": "nowhere"})
    with pytest.raises(st.ConfigError, match=r"learner.name='nowhere' is not registered in this process.*"
                                             r"stess_torch.register_learner\('nowhere', builder\)"):
        TrialRunner(cfg, tmp_path)
    with pytest.raises(st.InputError, match="builder must be callable"):
        st.register_learner("x", "not callable")
    with pytest.raises(st.InputError, match="name must be a non-empty string"):
        st.register_learner("", lambda *a: None)


@pytest.mark.parametrize("override,message", [("exp.rollouts=abc", "exp.rollouts='abc': must be a whole number"),
                                              ("trials=abc", "trials='abc': must be a whole number"),
                                              ("exp.rollouts=2.5", "exp.rollouts=2.5: must be a whole number")])
def test_counts_that_are_not_whole_numbers_are_named_before_anything_is_written(tmp_path, override, message):
    cfg = compose_config([*SHORT[:-1], override])
    with pytest.raises(st.ConfigError, match=message.replace(".", r"\.")):
        run_experiment(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_train_cli_refuses_a_bad_count_in_one_line_and_leaves_no_run_folder(tmp_path):
    run_dir = tmp_path / "outputs" / "reach2d_plane" / "now"
    res = train_cli(*SHORT, "exp.rollouts=2.5", f"hydra.run.dir={run_dir}")
    assert res.returncode == 2, res.stderr
    assert lines(res.stderr) == ["error: exp.rollouts=2.5: must be a whole number (at least 1)"]
    assert not run_dir.exists() and not run_dir.parent.exists()   # nor the exp folder it made


def test_ctrl_c_says_how_to_resume_in_one_line(tmp_path):
    run_dir = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "train.py"), *SHORT, "exp.rollouts=3000",
                             f"hydra.run.dir={run_dir}"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while not (run_dir / "checkpoint.pt").exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert lines(err) == [f"interrupted; resume with: stess-train resume={run_dir}"]


def test_gather_skips_a_garbage_summary_with_a_warning_naming_it_and_prints_the_rest(tmp_path):
    good, bad = tmp_path / "sweep" / "a", tmp_path / "sweep" / "b"
    good.mkdir(parents=True)
    bad.mkdir()
    (good / "summary.json").write_text(json.dumps({"exp": "reach3d", "trials": [], "collision_trials": 0,
                                                   "converged_trials": 0, "wall_time_s": 1.0}))
    (bad / "summary.json").write_text("{not json")
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "gather.py"), str(tmp_path / "sweep")],
                         capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    assert f"warning: skipped {bad / 'summary.json'}: not readable as JSON" in res.stderr
    assert "| a | reach3d |" in res.stdout and "| b |" not in res.stdout


def test_a_garbage_summary_is_named(tmp_path):
    (tmp_path / "summary.json").write_text("{not json")
    with pytest.raises(st.CheckpointError, match=rf"{tmp_path / 'summary.json'}: cannot be read as JSON"):
        read_summary(tmp_path)
    (tmp_path / "summary.json").write_text("[1, 2]")
    with pytest.raises(st.CheckpointError, match=r"summary.json: not a run's summary"):
        read_summary(tmp_path)


def test_resuming_a_finished_run_with_a_garbage_summary_names_the_file(tmp_path):
    cfg = compose_config([*SHORT, "exp.rollouts=17"])
    runner = TrialRunner(cfg, tmp_path, writer_factory=False)
    try:
        runner.run()
    finally:
        runner.close()
    (tmp_path / "summary.json").write_text("{not json")
    with pytest.raises(st.CheckpointError, match=rf"{tmp_path / 'summary.json'}: cannot be read as JSON"):
        run_experiment(cfg, tmp_path, resume=True)


def test_a_urdf_joint_with_lower_above_upper_is_blamed_on_the_urdf_not_q_home(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text("""<robot name="arm">
  <link name="base"/><link name="l1"/><link name="l2"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="2" upper="-2" velocity="1" effort="1"/></joint>
</robot>
""")
    with pytest.raises(st.InputError, match=rf"{urdf}: joint 'j2' has lower limit 2.0 > upper limit -2.0") as err:
        st.Robot.from_urdf(urdf, end_link="l2")
    assert "q_home" not in str(err.value)


def test_an_infinite_dt_is_named():
    robot = st.Robot.load("yumi_right")
    with pytest.raises(st.InputError, match=r"dt must be a positive, finite number of seconds, got inf"):
        st.KinematicSim(robot, st.Scene(robot.name), dt=float("inf"))


def test_a_target_of_two_numbers_is_named_when_the_task_is_made():
    with pytest.raises(st.InputError, match=r"PointPosition.target must have shape \(3,\).*got \(2,\)"):
        st.PointPosition([1, 2])


def test_a_custom_task_with_rows_of_the_wrong_shape_is_named():
    robot = st.Robot.load("yumi_right")

    class Flat(st.TaskDefinition):   # e of shape (B,) instead of (B, 1)
        dim = 1

        def compute(self, kin):
            p, J = kin.ee_position(), kin.ee_jacobian()
            return st.TaskRows(p[:, 2], J[:, 2:3], torch.zeros(1, 1), torch.zeros(1, 1))

    h = st.TaskHierarchy(robot, [st.Task("height", Flat(), st.FirstOrder(1.0))])
    with pytest.raises(st.InputError, match=r"task 'height' \(Flat\): TaskRows: e must have shape \(B, m\).*"
                                            r"got \(1,\)"):
        h(robot.q_home)


def test_a_nan_in_q_is_named_as_the_input():
    robot = st.Robot.load("yumi_right")
    h = st.TaskHierarchy(robot, [*st.safety_tasks(robot, {}), st.Task("reach", st.PointPosition([0.4, -0.2, 0.2]),
                                                                      st.FirstOrder(1.0))])
    q = robot.q_home.clone()
    q[3] = float("nan")
    with pytest.raises(st.InputError, match=r"input q has a non-finite entry nan at batch 0, joint 3"):
        h(q)
