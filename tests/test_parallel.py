"""Trials split over worker processes (workers=N) give the run directory of one process, and resume."""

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
from stess_torch.runs.checkpoint import CHECKPOINT, load_run_file
from stess_torch.runs.parallel import SHARDS, resolve_workers, shard_dir, shard_indices, usable_cores
from stess_torch.runs.run import run_experiment

ROOT = Path(__file__).resolve().parents[1]
# DAQP: deterministic, so the only differences left are those of batch composition (test_batching.py).
ARGS = ["exp=reach2d_plane", "sim=kinematic", "solver=daqp", "trials=3", "exp.rollouts=24", "exp.horizon_s=0.3",
        "progress=false"]
TOL = 1e-9   # a trial in a batch of 2 against the same trial in a batch of 3: the last bits of batched sums


def config(*overrides):
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        return compose("config", overrides=list(overrides))


def files(run_dir: Path) -> set[str]:
    """The run directory's files, TensorBoard event files counted per directory (their names hold the time)."""
    return {str(p.relative_to(run_dir).parent if "tb" in p.parts else p.relative_to(run_dir))
            for p in run_dir.rglob("*") if p.is_file()}


def test_shards_are_contiguous_cover_every_trial_and_differ_by_at_most_one():
    assert shard_indices(10, 3) == [[0, 1, 2, 3], [4, 5, 6], [7, 8, 9]]
    assert shard_indices(2, 2) == [[0], [1]]
    for n in range(1, 12):
        for k in range(1, n + 1):
            shards = shard_indices(n, k)
            assert sum(shards, []) == list(range(n))
            assert max(map(len, shards)) - min(map(len, shards)) <= 1
    with pytest.raises(ValueError, match="cannot split 3 trials into 4 shards"):
        shard_indices(3, 4)


def test_workers_setting_is_checked_and_auto_keeps_global_runs_in_one_process():
    assert resolve_workers(config(*ARGS, "workers=2")) == 2
    assert resolve_workers(config(*ARGS, "workers=8")) == 3   # at most one per trial
    assert resolve_workers(config(*ARGS, "workers=1"), 2) == 2   # a caller's value before the config's
    assert resolve_workers(config(*ARGS, "workers=auto")) == min(3, len(os.sched_getaffinity(0)))
    with pytest.raises(ConfigError, match=r"workers=0: need at least 1"):
        resolve_workers(config(*ARGS, "workers=0"))
    with pytest.raises(ConfigError, match=r"workers='two'"):
        resolve_workers(config(*ARGS, "workers=two"))
    # learner=gradient goes through the same trial runner: its trials split like PoWER's.
    gradient = [*ARGS, "learner=gradient"]
    assert resolve_workers(config(*gradient, "workers=auto")) == min(3, len(os.sched_getaffinity(0)))
    assert resolve_workers(config(*gradient, "workers=2")) == 2
    # The global-policy protocol keeps its trials in one process (one batch of random targets).
    glob = ["exp=reach2d_global", "learner=gradient", "policy=mlp", "trials=3"]
    assert resolve_workers(config(*glob, "workers=auto")) == 1
    with pytest.raises(ConfigError, match=r"workers=2: .*runs its trials in one process"):
        resolve_workers(config(*glob, "workers=2"))


def test_reproduce_reach_keeps_kinematic_experiments_whole_unless_told():
    import importlib.util

    spec = importlib.util.spec_from_file_location("reproduce_reach", ROOT / "scripts" / "reproduce_reach.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    if usable_cores() >= 2:   # auto is one worker per usable core
        assert script.pooled_workers(config("sim=bullet"), jobs=2) == 2
    assert script.pooled_workers(config("sim=bullet"), jobs=1) == 1
    assert script.pooled_workers(config("sim=kinematic"), jobs=2) == 1
    assert script.pooled_workers(config("sim=kinematic", "workers=2"), jobs=2) == 2


def test_two_workers_write_the_run_directory_of_one_process(tmp_path):
    one = run_experiment(config(*ARGS, "workers=1"), tmp_path / "one")
    two = run_experiment(config(*ARGS, "workers=2"), tmp_path / "two")
    assert files(tmp_path / "two") == files(tmp_path / "one")
    assert not (tmp_path / "two" / SHARDS).exists()
    assert [t["seed"] for t in two["trials"]] == [0, 1, 2]
    exact = ("seed", "collided", "converged", "rollouts", "rollouts_to_converge", "nan_rollouts")
    for a, b in zip(one["trials"], two["trials"], strict=True):
        assert {k: a[k] for k in exact} == {k: b[k] for k in exact}
        assert a["final_distance"] == pytest.approx(b["final_distance"], abs=TOL)
    for k in ("collision_trials", "converged_trials", "mean_rollouts_to_converge", "kernel_counts", "exp", "sim"):
        assert one[k] == two[k], k
    for i in range(3):
        a = np.load(tmp_path / "one" / f"trial_{i:02d}" / "rollouts.npz")
        b = np.load(tmp_path / "two" / f"trial_{i:02d}" / "rollouts.npz")
        assert np.allclose(a["R"], b["R"], atol=TOL, rtol=0) and a["R"].size == int(one["trials"][i]["rollouts"])
        assert np.allclose(a["q"], b["q"], atol=1e-6, rtol=0)   # stored as float32
        p1 = load_run_file(tmp_path / "one" / f"trial_{i:02d}" / "policy.pt")
        p2 = load_run_file(tmp_path / "two" / f"trial_{i:02d}" / "policy.pt")
        assert torch.allclose(p1["theta"], p2["theta"], atol=TOL, rtol=0)


def test_an_error_in_the_shards_reaches_the_caller_as_one_config_error(tmp_path):
    # Every shard builds the same setup, so each finds the plate inside the arm; the parent re-raises it.
    cfg = config("exp=reach3d_avoid", "sim=kinematic", "trials=2", "workers=2", "progress=false",
                 "exp.plate.center=[0.366,-0.312,0.342]")   # on the gripper's start position
    with pytest.raises(ConfigError, match=r"obstacle 'plate' overlaps the robot at the start configuration"):
        run_experiment(cfg, tmp_path)


def shard_iterations(run_dir: Path) -> int:
    """Lockstep iterations checkpointed by the slowest shard so far (0 before the first)."""
    done = []
    for k in range(2):
        try:
            state = load_run_file(shard_dir(run_dir, k) / CHECKPOINT)
        except Exception:  # noqa: BLE001 - not written yet, or being renamed into place
            return 0
        done.append(state["iteration"])
    return min(done)


def children(pid: int) -> list[int]:
    with open(f"/proc/{pid}/task/{pid}/children") as f:
        return [int(c) for c in f.read().split()]


def running(pid: int) -> bool:
    """Alive and not a zombie (an orphan's zombie may wait for a reaper that never comes in a container)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            return next(line for line in f if line.startswith("State:")).split()[1] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads worker processes from /proc (Linux)")
def test_killed_sharded_run_stops_its_workers_and_resumes_to_the_uninterrupted_result(tmp_path):
    # Seed 1 does not converge in 100 roll-outs (about 4 s): its shard is still learning when the parent dies.
    args = [a for a in ARGS if not a.startswith(("trials", "exp.rollouts"))] + ["trials=2", "workers=2",
                                                                                "exp.rollouts=100"]
    killed = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(ROOT), HYDRA_FULL_ERROR="0")
    train = [sys.executable, str(ROOT / "scripts" / "train.py")]
    proc = subprocess.Popen([*train, *args, f"hydra.run.dir={killed}"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 600   # generous: another job may share both cores
    while shard_iterations(killed) < 2:   # iteration 1 is the initial roll-outs; 2: an update done
        assert proc.poll() is None, f"train.py ended before it could be killed:\n{proc.stdout.read()}"
        assert time.monotonic() < deadline, "no shard checkpoints within 600 s"
        time.sleep(0.02)
    workers = children(proc.pid)
    assert len(workers) >= 2 and all(running(w) for w in workers)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 20   # orphaned workers stop instead of running on (a shard takes minutes)
    while any(running(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert not any(running(w) for w in workers), "a worker ran on after its parent was killed"
    assert not (killed / "summary.json").exists(), "the run must be killed mid-run"

    expected = run_experiment(config(*args), tmp_path / "ref")
    resumed = subprocess.run([*train, f"resume={killed}", "progress=false"], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=600, check=False)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    got = json.loads((killed / "summary.json").read_text())
    assert {k: v for k, v in got.items() if k != "wall_time_s"} == \
        {k: v for k, v in expected.items() if k != "wall_time_s"}
    for trial in ("trial_00", "trial_01"):   # same shards, same batches: exactly equal, none lost or repeated
        a, b = np.load(killed / trial / "rollouts.npz"), np.load(tmp_path / "ref" / trial / "rollouts.npz")
        for key in a.files:
            assert np.array_equal(a[key], b[key]), (trial, key)
    assert not (killed / SHARDS).exists()
