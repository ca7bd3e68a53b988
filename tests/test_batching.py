"""Trials advancing together as one batch give what they give one by one with the same seeds."""

from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module

from stess_torch.experiments.rollout import ExploringCommand, rollout
from stess_torch.robot import Robot
from stess_torch.runs.devices import tensors_to
from stess_torch.runs.runner import ReachRunner
from stess_torch.sim import make_sim

ROOT = Path(__file__).resolve().parents[1]
# DAQP, because it is deterministic: ProxSuite is not even for one batch size (two identical
# cold solves can differ by ~1e-9), which would test ProxSuite rather than the batching.
ARGS = ["exp=reach3d_avoid", "sim=kinematic", "solver=daqp", "exp.rollouts=19", "exp.horizon_s=0.4",
        "progress=false", "checkpoint=false"]
# Not bit-identical: batched kernels (torch FK, numpy matmul/SVD in the cascade) sum in an order
# that depends on the batch size, so B = 3 and B = 1 differ in the last bits, and a roll-out's
# closed loop grows that to ~1e-10 (measured: returns 5e-10 apart over 25 roll-outs of 1 s).
TOL = 1e-9


def run(tmp_path, seed: int, trials: int):
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        cfg = compose("config", overrides=[*ARGS, f"seed={seed}", f"trials={trials}"])
    runner = ReachRunner(cfg, tmp_path / f"s{seed}_t{trials}")
    try:
        summary = runner.run()
    finally:
        runner.close()
    return runner.trials, summary


def test_batched_trials_equal_trials_run_one_by_one(tmp_path):
    batched, summary = run(tmp_path, 0, 3)
    for i, t in enumerate(batched):
        (alone,), single = run(tmp_path, i, 1)
        assert t.seed == alone.seed == i
        assert len(t.returns) == len(alone.returns) == t.learner.n_rollouts
        assert np.allclose(t.returns, alone.returns, atol=TOL, rtol=0)
        assert np.allclose([r for _, r in t.eval_returns], [r for _, r in alone.eval_returns], atol=TOL, rtol=0)
        assert np.allclose(np.stack(t.q), np.stack(alone.q), atol=1e-6, rtol=0)   # stored as float32
        verdict = {k: v for k, v in summary["trials"][i].items()
                   if k not in ("min_clearance", "final_distance", "max_safety_slack")}
        assert verdict == {k: v for k, v in single["trials"][0].items() if k in verdict}
        assert summary["trials"][i]["final_distance"] == pytest.approx(single["trials"][0]["final_distance"],
                                                                       abs=TOL)


def test_bullet_batch_runs_separate_robots_like_single_ones(tmp_path):
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        cfg = compose("config", overrides=["exp=reach3d_avoid", "sim=kinematic", "solver=daqp", "trials=1",
                                           "progress=false"])
    runner = ReachRunner(cfg, tmp_path)
    sim = make_sim("bullet", runner.robot, runner.setup.scene, dt=0.01)
    try:
        learner = runner.trials[0].learner
        learner.gamma = learner.gamma * 100   # move the arms visibly in 25 steps
        ex = [learner.ask() for _ in range(3)]
        base, noise = torch.stack([e.base for e in ex]), torch.stack([e.noise for e in ex])
        together = rollout(runner.setup, sim, ExploringCommand(runner.template, base, noise), 25)
        alone = [rollout(runner.setup, sim, ExploringCommand(runner.template, base[[b]], noise[[b]]), 25)
                 for b in range(3)]
    finally:
        sim.close()
        runner.close()
    assert (together.q[:, -1] - together.q[:, 0]).norm(dim=1).min() > 1e-3
    for b in range(3):
        assert torch.allclose(together.q[b], alone[b].q[0], atol=TOL, rtol=0)
        assert torch.allclose(together.min_clearance[b], alone[b].min_clearance[0], atol=1e-7, rtol=0)


def test_tensors_to_carries_the_whole_setup(tmp_path):
    # The device path without a GPU: convert to float32 instead of moving to cuda (the same
    # walk); every floating tensor the setup's hierarchy, tasks, scene and closures hold must
    # be found. Geometry primitives are exempt: they keep float64 (their __post_init__ casts)
    # and move their tensors to the query's device and dtype when used (geometry._like).
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        cfg = compose("config", overrides=["exp=reach2d_plane", "sim=kinematic", "trials=1"])
    runner = ReachRunner(cfg, tmp_path)
    runner.close()
    before = runner.setup.hierarchy
    setup = tensors_to(runner.setup, torch.device("cpu"), torch.float32)
    assert setup.hierarchy is before, "our objects are changed in place"
    assert setup.robot.dtype == torch.float32 and setup.q0.dtype == torch.float32

    left = []

    def walk(obj, path, seen):
        if id(obj) in seen:
            return
        seen.add(id(obj))
        if hasattr(obj, "signed_distance"):
            return
        if isinstance(obj, torch.Tensor):
            if obj.is_floating_point() and obj.dtype != torch.float32:
                left.append(path)
        elif isinstance(obj, (list, tuple)):
            for i, v in enumerate(obj):
                walk(v, f"{path}[{i}]", seen)
        elif isinstance(obj, dict):
            for k, v in obj.items():
                walk(v, f"{path}[{k!r}]", seen)
        elif callable(obj) and getattr(obj, "__closure__", None):
            for i, c in enumerate(obj.__closure__):
                walk(c.cell_contents, f"{path}<closure {i}>", seen)
        elif type(obj).__module__.startswith("stess_torch") and hasattr(obj, "__dict__") and not isinstance(obj, Robot):
            for k, v in vars(obj).items():
                walk(v, f"{path}.{k}", seen)

    walk(setup, "setup", set())
    assert not left, f"left behind: {left[:5]}"


def test_several_rollouts_per_iteration_share_an_iteration(tmp_path):
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        cfg = compose("config", overrides=[*ARGS, "exp.rollouts=21", "exp.horizon_s=0.1", "trials=2",
                                           "rollouts_per_iteration=3"])
    runner = ReachRunner(cfg, tmp_path)
    try:
        summary = runner.run()
    finally:
        runner.close()
    # 15 initial roll-outs, then 3 per iteration: 1 + 2 iterations, 21 roll-outs; PoWER may update after
    # every roll-out from the 15th on (7 of them; only those that change its K best do).
    assert runner.iteration == 3
    for t, rec in zip(runner.trials, summary["trials"], strict=True):
        assert rec["rollouts"] == len(t.returns) == 21 and 1 <= t.learner.n_updates <= 7
        assert len(t.eval_returns) == 2   # one noise-free evaluation per iteration after an update
