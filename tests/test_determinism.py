"""Two identical runs with the defaults (solver=proxsuite, the fastest available paths: the compiled level
loop, chain and rows) give identical run directories, in one process, in two, and with the trials split
over two worker processes each; so do runs on the reference path (the torch kinematics and the Python loop).

ProxSuite's vectorized builds answer the same QP differently in the last bits
depending on where its workspace lies in memory (docs/scale.md, "Bit for bit");
over an Exp 2 run such bits changed outcomes. The backend now polishes every
answer at its active set (proxsuite_backend.py ``_polish``). Without the polish
(``+solver.polish=false``) these runs differ (measured: q up to 1.7 rad apart,
summary.json differing).

A real Exp 2 stack (joint limits, plate clearance, the learned reach) with
three lockstep trials, i.e. batched cascades at B > 4 where the active-set
guesses and ProxSuite both answer. Compared exactly: summary.json without its
wall time, and every array of every trial's rollouts.npz.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from stess_torch.runs.config import compose_config
from stess_torch.runs.run import run_experiment

ROOT = Path(__file__).resolve().parents[1]
OVERRIDES = ["exp=reach3d_avoid", "sim=kinematic", "solver=proxsuite", "trials=3", "exp.rollouts=40",
             "exp.horizon_s=1.5", "workers=1", "progress=false"]


def contents(run_dir: Path):
    summary = json.loads((run_dir / "summary.json").read_text())
    summary.pop("wall_time_s")
    arrays = {}
    for f in sorted(run_dir.glob("trial_*/rollouts.npz")):
        with np.load(f) as data:
            arrays.update({f"{f.parent.name}/{k}": data[k] for k in data.files})
    assert len(arrays) >= 3 * 4, f"expected the rollouts of 3 trials in {run_dir}, got {sorted(arrays)}"
    return summary, arrays


def assert_identical(a: Path, b: Path):
    (sa, xa), (sb, xb) = contents(a), contents(b)
    assert sa == sb, "summary.json differs between identical runs"
    assert sorted(xa) == sorted(xb)
    differ = [k for k in xa if not np.array_equal(xa[k], xb[k], equal_nan=xa[k].dtype.kind in "fc")]
    assert not differ, f"rollouts.npz arrays differ between identical runs: {differ}"


def test_two_runs_in_one_process_are_identical(tmp_path):
    cfg = compose_config(OVERRIDES)
    for name in ("a", "b"):
        run_experiment(cfg, tmp_path / name)
    assert_identical(tmp_path / "a", tmp_path / "b")


def run_in_processes(overrides: list[str], tmp_path: Path, names=("a", "b")) -> None:
    """train.py with ``overrides`` in a fresh process per name, into tmp_path/<name>."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    for name in names:
        subprocess.run([sys.executable, str(ROOT / "scripts" / "train.py"), *overrides,
                        f"hydra.run.dir={tmp_path / name}"], cwd=tmp_path, env=env, check=True,
                       stdout=subprocess.DEVNULL)


def test_two_runs_in_two_processes_are_identical(tmp_path):
    run_in_processes(OVERRIDES, tmp_path)
    assert_identical(tmp_path / "a", tmp_path / "b")


def test_two_runs_over_two_workers_are_identical(tmp_path):
    """workers=2: the trials split over two worker processes, twice. (Against workers=1 the batches differ,
    and batched sums with them: equal to the last bits only, tests/test_parallel.py.)"""
    for name in ("a", "b"):
        run_experiment(compose_config([*OVERRIDES, "workers=2"]), tmp_path / name, workers=2)
    assert_identical(tmp_path / "a", tmp_path / "b")


def test_the_defaults_are_the_compiled_paths_where_built():
    """What the runs above exercise: every fast path, where its extension is built."""
    from conftest import require_compiled_cascade

    from stess_torch.hierarchy.task_hierarchy import make_solver
    from stess_torch.robot import Robot
    from stess_torch.runs.factories import use_config_kinematics

    require_compiled_cascade()
    cfg = compose_config(OVERRIDES)
    robot = use_config_kinematics(Robot.load("yumi_right"), cfg.robot)
    assert robot._kinematics_args() == ("compiled", None, True)
    assert make_solver({"backend": "proxsuite"}).backend.compiled


def test_reference_path_runs_are_identical_in_one_and_in_two_processes(tmp_path):
    """robot.kinematics=torch +solver.compiled=false (pytorch-kinematics, the torch rows, the Python level
    loop): a run in this process and two in fresh processes give the same run directory. The compiled
    loop's ProxSuite is compiled from the headers with the compiler's default instruction set (SSE2
    here), which does not depend on where the workspace lies (those runs were identical even with
    +solver.polish=false); for the Python loop's vectorized ProxSuite the polish is what makes its
    answers exact."""
    overrides = [*OVERRIDES, "robot.kinematics=torch", "+solver.compiled=false"]
    run_experiment(compose_config(overrides), tmp_path / "here")
    run_in_processes(overrides, tmp_path)
    assert_identical(tmp_path / "here", tmp_path / "a")
    assert_identical(tmp_path / "a", tmp_path / "b")
