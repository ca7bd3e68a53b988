"""A vector run's configuration log: bounded chunks, every arm-step once, replayed by scripts/audit_rl.py."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import stess_torch.envs  # noqa: F401  (registers the environments)
from stess_torch.envs.training_log import VectorAudit

ROOT = Path(__file__).resolve().parents[1]
B, STEPS, EVERY = 8, 40, 50


def _audit_rl():
    spec = importlib.util.spec_from_file_location("audit_rl", ROOT / "scripts" / "audit_rl.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _self_touching_q(robot, meshes) -> np.ndarray:
    """A seeded draw over the joint box at which the arm's meshes touch themselves."""
    at_start = set(meshes.touching(robot.q_home))
    lo, hi = robot.q_lower.clamp(min=-math.pi), robot.q_upper.clamp(max=math.pi)
    gen = torch.Generator().manual_seed(0)
    for _ in range(200):
        q = lo + torch.rand(robot.n_dof, generator=gen, dtype=torch.float64) * (hi - lo)
        if set(meshes.touching(q)) - at_start:
            return q.numpy().astype(np.float32)
    raise AssertionError("no self-touching draw in 200")


def test_vector_run_chunks_are_bounded_and_audited(tmp_path):
    vec = gym.make_vec("stess_torch/ReachAvoid-v0", num_envs=B, vectorization_mode="vector_entry_point",
                       exp_overrides={"horizon_s": 0.1})   # 10-step episodes: autoresets inside the run
    env = VectorAudit(vec, tmp_path / "qlog", EVERY)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(STEPS):
        env.step(rng.uniform(-0.5, 0.5, (B, 3)))
    env.flush()
    chunks = sorted((tmp_path / "qlog").glob("steps_*.npz"))
    rows, starts, clear = [], [], []
    for c in chunks:
        with np.load(c) as z:
            rows.append(len(z["q"]))
            clear.append(z["clearance"])
            starts.append(int(z["first_step"]))
            assert z["q"].dtype == np.float32 and len(z["arm"]) == len(z["q"])
    # three 10-step episodes end in the 40 steps, each followed by a reset step, which is no arm-step
    assert sum(rows) == env.steps == B * (STEPS - 3) and env.episodes == 3 * B
    assert len(chunks) >= 5 and max(rows) <= EVERY + B - 1            # bounded: flushed once past qlog_every
    assert starts == np.concatenate([[0], np.cumsum(rows)[:-1]]).tolist()
    clearances = np.concatenate(clear)
    summary = {"env_id": "stess_torch/ReachAvoid-v0", "env": "ReachAvoid", "algo": "random", "seed": 0,
               "timesteps": env.steps, "training_collisions": env.collisions}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    audit_rl = _audit_rl()
    got = audit_rl.audit(tmp_path)
    assert got["steps_replayed"] == env.steps and got["qlog_chunks"] == len(chunks)
    assert got["bullet_contact_steps"] == 0 and got["bullet_self_contact_steps"] == 0
    assert got["bullet_min_clearance"] > 0
    part = audit_rl.audit(tmp_path, stride=7, near=float(np.sort(clearances)[5]))
    assert part["steps_logged"] == env.steps and part["steps_replayed"] == -(-env.steps // 7) + 5 - \
        int((np.flatnonzero(clearances < np.sort(clearances)[5]) % 7 == 0).sum())
    # one logged configuration folded into itself: the mesh audit finds exactly it
    from stess_torch.sim.bullet_self_collision import MeshSelfContacts
    robot = vec.unwrapped.robot
    meshes = MeshSelfContacts(robot)
    try:
        bad = _self_touching_q(robot, meshes)
    finally:
        meshes.close()
    np.savez_compressed(tmp_path / "qlog" / "steps_99999999.npz", q=bad[None], clearance=np.ones(1, np.float32),
                        collided=np.zeros(1, bool), episode=np.zeros(1, np.int32), arm=np.zeros(1, np.int32),
                        first_step=np.int64(env.steps))
    assert audit_rl.audit(tmp_path)["bullet_self_contact_steps"] == 1
    env.close()
