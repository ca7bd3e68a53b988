"""Opening someone else's run directory never runs their code: every .pt is read with weights_only=True.

The hostile files carry a pickle whose unpickling would touch a marker file;
each test first shows that the payload is live (plain unpickling creates its
marker), then that replay, resume and the checkpointer refuse the file by name
and that their marker never appears.
"""

import os
import pathlib
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from stess_torch.errors import CheckpointError, StessError
from stess_torch.learners.gradient import GradientLearner
from stess_torch.policies import MLPPolicy
from stess_torch.runs.checkpoint import (
    CHECKPOINT,
    LOGS,
    VERSION,
    Checkpointer,
    atomic_save,
    from_safe,
    load_run_file,
    to_safe,
)
from stess_torch.runs.runner import ReachRunner

ROOT = Path(__file__).resolve().parents[1]
RUN_ARGS = ["exp=reach2d_plane", "sim=kinematic", "solver=daqp", "trials=1", "workers=1", "exp.rollouts=20",
            "exp.horizon_s=0.3", "progress=false"]


class Payload:
    """Unpickling this touches ``marker`` (a hostile run file would do worse the same way)."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (pathlib.Path(self.marker),))


class ShellPayload(Payload):
    """The same through a shell command."""

    def __reduce__(self):
        return (os.system, (f"touch '{self.marker}'",))


def error_lines(done: subprocess.CompletedProcess) -> list[str]:
    """stderr's error lines (PyBullet prints its build time there from C)."""
    return [line for line in done.stderr.splitlines() if line.startswith("error:")]


def script(name: str, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), HYDRA_FULL_ERROR="0")
    return subprocess.run([sys.executable, str(ROOT / "scripts" / name), *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


def assert_live(obj, tmp_path: Path, marker: Path) -> None:
    """The payload really runs when unpickled the unsafe way (so the refusals below mean something)."""
    probe = tmp_path / "probe.pt"
    torch.save(obj, probe)
    assert not marker.exists()
    torch.load(probe, weights_only=False)
    assert marker.exists(), "the test payload did not run: the refusal tests would prove nothing"
    marker.unlink()
    probe.unlink()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A real, finished short run of train.py (PoWER, RBF policy, KinematicSim)."""
    out = tmp_path_factory.mktemp("run") / "run"
    done = script("train.py", *RUN_ARGS, f"hydra.run.dir={out}")
    assert done.returncode == 0, done.stdout + done.stderr
    return out


def hostile_copy(run_dir: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "foreign_run"
    shutil.copytree(run_dir, copy)
    return copy


# ------------------------------------------------------------------------- what we write loads safely
def test_every_file_a_real_run_writes_loads_with_weights_only(run_dir):
    for f in (run_dir / CHECKPOINT, run_dir / "trial_00" / "policy.pt"):
        raw = torch.load(f, weights_only=True)   # torch's own safe loader, not ours
        assert isinstance(raw, dict) and raw
    state = load_run_file(run_dir / CHECKPOINT)
    assert state["version"] == VERSION and state["finished"]
    name, key, *_ = state["rng"]["numpy"]   # numpy's state comes back as numpy's tuple
    assert name == "MT19937" and key.dtype == np.uint32 and key.shape == (624,)
    np.random.set_state(state["rng"]["numpy"])
    saved = load_run_file(run_dir / "trial_00" / "policy.pt")
    assert set(saved) == {"policy", "theta", "policy_cfg", "exp"} and saved["policy_cfg"]["name"] == "rbf"


def test_a_real_run_resumes_and_replays(run_dir, tmp_path):
    copy = hostile_copy(run_dir, tmp_path)   # a clean copy here: the module's run stays untouched
    resumed = script("train.py", f"resume={copy}", "progress=false")
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    replay = script("replay.py", str(copy / "trial_00"), "--frames", "2")
    assert replay.returncode == 0, replay.stdout + replay.stderr
    assert "min clearance" in replay.stdout and (copy / "trial_00" / "replay.png").stat().st_size > 0


def runner_cfg():
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        return compose("config", overrides=[*RUN_ARGS[:-2], "exp.rollouts=18", "exp.horizon_s=0.1"])


def one_iteration_runner(tmp_path) -> ReachRunner:
    """A runner that has done one lockstep iteration and checkpointed it (the caller closes it)."""
    runner = ReachRunner(runner_cfg(), tmp_path)
    runner._iterate(list(runner.trials), 18, {}, None)
    runner.checkpointer.save(1, runner.trials, {}, {}, 0.0)
    return runner


def test_checkpoint_logs_hold_numpy_records_as_tensors_and_give_them_back(tmp_path):
    runner = one_iteration_runner(tmp_path)
    try:
        q_before = [a.copy() for a in runner.trials[0].q]
    finally:
        runner.close()
    log = tmp_path / LOGS / "iter_000001.pt"
    raw = torch.load(log, weights_only=True)
    assert isinstance(raw[0]["q"][0]["__ndarray__"], torch.Tensor)
    fresh = ReachRunner(runner_cfg(), tmp_path)
    try:
        Checkpointer(tmp_path).load(fresh.trials)
        q_after = fresh.trials[0].q
        assert len(q_after) == len(q_before) > 0
        for a, b in zip(q_after, q_before, strict=True):
            assert isinstance(a, np.ndarray) and a.dtype == np.float32 and np.array_equal(a, b)
    finally:
        fresh.close()


def test_to_safe_round_trips_numpy_and_flattens_omegaconf(tmp_path):
    obj = {"a": np.arange(6, dtype=np.float32).reshape(2, 3)[:, ::2], "s": np.float64(0.25), "b": np.bool_(True),
           "t": (1, np.int64(7)), "cfg": OmegaConf.create({"hidden": [64, 64], "act": "tanh"}), "x": torch.ones(2)}
    atomic_save(obj, tmp_path / "f.pt")
    back = load_run_file(tmp_path / "f.pt")
    assert np.array_equal(back["a"], obj["a"]) and back["a"].dtype == np.float32
    assert isinstance(back["s"], np.float64) and back["s"] == 0.25 and back["b"] is np.True_
    assert back["t"] == (1, 7) and isinstance(back["t"][1], np.int64)
    assert back["cfg"] == {"hidden": [64, 64], "act": "tanh"} and type(back["cfg"]["hidden"]) is list
    assert torch.equal(back["x"], obj["x"])
    assert from_safe(to_safe([np.zeros(0)]))[0].shape == (0,)
    state = MLPPolicy(3, 3, hidden=(4,)).state_dict()   # an OrderedDict whose _metadata load_state_dict reads
    atomic_save({"policy": state}, tmp_path / "p.pt")
    back = load_run_file(tmp_path / "p.pt")["policy"]
    assert type(back) is type(state) and list(back) == list(state) and back._metadata == state._metadata
    with pytest.raises(CheckpointError, match="dtype <U3"):
        to_safe({"names": np.array(["abc"])})


def test_policy_cfg_holding_a_listconfig_is_refused_unless_written_by_atomic_save(tmp_path):
    # What runner._finish writes for policy=mlp: dict(cfg.policy) keeps `hidden` a ListConfig.
    policy_cfg = dict(OmegaConf.create({"name": "mlp", "hidden": [64, 64]}))
    torch.save({"policy": {}, "policy_cfg": policy_cfg}, tmp_path / "policy.pt")
    with pytest.raises(CheckpointError, match=r"policy\.pt: holds non-tensor Python objects \(omegaconf"):
        load_run_file(tmp_path / "policy.pt")
    atomic_save({"policy": {}, "policy_cfg": policy_cfg}, tmp_path / "policy.pt")
    assert load_run_file(tmp_path / "policy.pt")["policy_cfg"]["hidden"] == [64, 64]


def test_gradient_learner_state_loads_with_weights_only(tmp_path):
    policy = MLPPolicy(3, 3, hidden=(8,), init_seed=0)
    learner = GradientLearner(policy, lr=0.01, lr_decay=0.9)
    loss = (policy(torch.randn(4, 3, dtype=policy_dtype(policy))).pow(2).sum()
            + sum(p.sum() for p in policy.parameters()))
    learner.step(loss, episodes=4)
    atomic_save({"learner": learner.state_dict(), "policy": policy.state_dict()}, tmp_path / "g.pt")
    raw = torch.load(tmp_path / "g.pt", weights_only=True)
    other = GradientLearner(MLPPolicy(3, 3, hidden=(8,), init_seed=1), lr=0.01, lr_decay=0.9)
    other.load_state_dict(raw["learner"])
    assert other.n_updates == learner.n_updates == 1
    exp_avg = learner.optimizer.state_dict()["state"][0]["exp_avg"]
    assert other.optimizer.state_dict()["state"][0]["exp_avg"].equal(exp_avg)


def policy_dtype(policy) -> torch.dtype:
    return next(policy.parameters()).dtype


# ------------------------------------------------------------------------- hostile files are refused
def test_replay_refuses_a_policy_pt_that_would_run_code(run_dir, tmp_path):
    marker = tmp_path / "pwned_replay"
    payload = {"policy": Payload(marker), "theta": torch.zeros(3)}
    assert_live(payload, tmp_path, marker)
    foreign = hostile_copy(run_dir, tmp_path)
    torch.save(payload, foreign / "trial_00" / "policy.pt")
    done = script("replay.py", str(foreign / "trial_00"))
    assert done.returncode == 2, done.stdout + done.stderr
    err = error_lines(done)
    assert len(err) == 1 and "policy.pt" in err[0] and "will not be unpickled" in err[0], done.stderr
    assert "(getattr)" in err[0]   # names what it refused to load
    assert not marker.exists(), "replay unpickled the hostile policy.pt"


def test_resume_refuses_a_checkpoint_that_would_run_code(run_dir, tmp_path):
    marker = tmp_path / "pwned_resume"
    payload = {"version": VERSION, "config": ShellPayload(marker), "finished": False}
    assert_live(payload, tmp_path, marker)
    foreign = hostile_copy(run_dir, tmp_path)
    torch.save(payload, foreign / CHECKPOINT)
    done = script("train.py", f"resume={foreign}", "progress=false")
    assert done.returncode == 2, done.stdout + done.stderr
    err = error_lines(done)
    assert len(err) == 1 and str(foreign / CHECKPOINT) in err[0] and "will not be unpickled" in err[0], done.stderr
    assert "posix.system" in err[0]
    assert not marker.exists(), "resume unpickled the hostile checkpoint.pt"


def test_checkpointer_refuses_a_log_that_would_run_code(tmp_path):
    one_iteration_runner(tmp_path).close()
    marker = tmp_path / "pwned_log"
    log = tmp_path / LOGS / "iter_000001.pt"
    torch.save({0: {"q": [Payload(marker)]}}, log)
    fresh = ReachRunner(runner_cfg(), tmp_path)
    try:
        with pytest.raises(CheckpointError, match=r"iter_000001\.pt: holds non-tensor Python objects"):
            Checkpointer(tmp_path).load(fresh.trials)
    finally:
        fresh.close()
    assert not marker.exists()


def test_a_raw_pickle_is_refused_too(tmp_path):
    marker = tmp_path / "pwned_raw"
    path = tmp_path / "policy.pt"
    raw = pickle.dumps({"policy": Payload(marker)}, protocol=2)   # not torch's zip format
    pickle.loads(raw)
    assert marker.exists(), "the test payload did not run"
    marker.unlink()
    path.write_bytes(raw)
    with pytest.raises(CheckpointError, match="will not be unpickled") as e:
        load_run_file(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)
    assert not marker.exists()


def test_missing_damaged_and_foreign_files_name_the_file(tmp_path):
    with pytest.raises(CheckpointError, match=r"no policy\.pt in "):
        load_run_file(tmp_path / "policy.pt")
    (tmp_path / "policy.pt").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(CheckpointError, match=r"policy\.pt: cannot be read") as e:
        load_run_file(tmp_path / "policy.pt")
    assert "\n" not in str(e.value) and isinstance(e.value, StessError)
    torch.save([1, 2], tmp_path / "list.pt")
    with pytest.raises(CheckpointError, match=r"list\.pt: expected a dict, found a list"):
        load_run_file(tmp_path / "list.pt")
