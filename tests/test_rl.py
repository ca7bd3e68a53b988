"""Deep RL in the safe space (stess-train-rl): the pipeline's outputs, no collision, counted collisions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import stess_torch.envs  # noqa: F401  (registers the environments)
from stess_torch.cli.train_rl import check_config, unknown_key
from stess_torch.envs.training_log import AuditWrapper

ROOT = Path(__file__).resolve().parents[1]
SAFE_ENVS = ("ReachAvoid", "ReachPlane", "ReachAvoidRandom", "ReachPlaneRandom")
needs_sb3 = pytest.mark.skipif(
    __import__("importlib").util.find_spec("stable_baselines3") is None,
    reason='the rl extra (stable-baselines3) is not installed: pip install -e ".[rl]"')


def train_rl(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "train_rl.py"), *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT, check=False)


@needs_sb3
def test_ppo_and_sac_on_every_safe_env_write_outputs_and_never_collide(tmp_path):
    # One process, a sequential sweep: 8 short runs (200-256 steps each) stay under a minute.
    out = train_rl("-m", f"env={','.join(SAFE_ENVS)}", "algo=ppo,sac", "timesteps=200", "ppo.n_steps=128",
                   "sac.learning_starts=100", "eval.heldout=1", "qlog_every=128", "checkpoint_every=200",
                   "progress=false", f"hydra.sweep.dir={tmp_path}", "hydra.sweep.subdir=${env}/${algo}")
    assert out.returncode == 0, out.stderr[-3000:]
    for env in SAFE_ENVS:
        for algo in ("ppo", "sac"):
            d = tmp_path / env / algo
            s = json.loads((d / "summary.json").read_text())
            assert (s["env"], s["algo"], s["safe"]) == (env, algo, True)
            assert s["timesteps"] >= 200 and s["episodes"] >= 1
            assert s["training_collisions"] == 0 and s["collision_episodes"] == 0, s
            assert s["eval"]["collisions"] == 0 and s["min_clearance"] >= 0.0
            assert s["eval"]["episodes"] == 1
            assert 0.0 <= s["success_rate"] <= 1.0 and s["wall_time_s"] > 0
            assert (d / "model.zip").stat().st_size > 0
            assert list((d / "tb").rglob("events.out.tfevents*")), f"no TensorBoard events in {d}"
            chunks = sorted((d / "qlog").glob("steps_*.npz"))
            logged = [np.load(c) for c in chunks]
            # every training step's configuration is in the log, once, in order
            assert sum(len(z["q"]) for z in logged) == s["timesteps"]
            assert [int(z["first_step"]) for z in logged] == list(np.cumsum([0] + [len(z["q"]) for z in logged])[:-1])
            assert all(z["q"].dtype == np.float32 and z["q"].shape[1] == 7 for z in logged)
            assert not any(z["collided"].any() for z in logged)
    # scripts/gather_rl.py tables the same runs: one row a run, one a cell (a single seed here)
    for flag, cols in (("--per-run", 12), (None, 11)):
        out = subprocess.run([sys.executable, str(ROOT / "scripts" / "gather_rl.py"), str(tmp_path)]
                             + ([flag] if flag else []), capture_output=True, text=True, check=True)
        table = [line.split("|")[1:-1] for line in out.stdout.splitlines()[2:]]
        assert sorted((r[0].strip(), r[1].strip()) for r in table) == sorted(
            (e, a.upper()) for e in SAFE_ENVS for a in ("ppo", "sac")), out.stdout
        assert all(len(r) == cols for r in table)
        collisions = [r[8 if flag else 7].strip() for r in table]
        assert collisions == ["0"] * 8, out.stdout


def test_audit_counts_the_baselines_collisions(tmp_path):
    # Driving straight at the target through the plate: the baseline hits it, the wrapper counts it.
    env = AuditWrapper(gym.make("stess_torch/ReachAvoidUnsafe-v0"), tmp_path / "qlog", qlog_every=1000)
    obs, _ = env.reset(seed=0)
    for _ in range(200):
        obs, reward, term, trunc, info = env.step(np.clip(5 * obs[-3:], -0.5, 0.5).astype(np.float32))
        if term or trunc:
            break
    env.flush()
    assert info["collided"] and term and reward < -0.9      # a collision ends the episode with −1
    assert (env.collisions, env.collision_episodes, env.episodes) == (1, 1, 1)
    assert env.min_clearance < 0
    z = np.load(tmp_path / "qlog" / "steps_00000000.npz")
    assert z["collided"].sum() == 1 and len(z["q"]) == env.steps
    safe = gym.make("stess_torch/ReachAvoid-v0").unwrapped
    # the same scene and start: only the clearance level differs
    assert [[t.name for t in lvl] for lvl in env.unwrapped.setup.hierarchy.levels] == [["joint_limits"], ["move"]]
    assert [[t.name for t in lvl] for lvl in safe.setup.hierarchy.levels] == [["joint_limits"], ["avoid_plate"],
                                                                              ["move"]]
    assert np.allclose(env.unwrapped.target_world.numpy(), safe.target_world.numpy())


@needs_sb3
def test_ppo_on_a_vector_env_logs_every_arm_step(tmp_path):
    out = train_rl("algo=ppo", "env=ReachAvoid", "num_envs=8", "timesteps=512", "ppo.n_steps=32", "ppo.batch_size=128",
                   "qlog_every=100", "checkpoint_every=256", "progress=false", f"hydra.run.dir={tmp_path}")
    assert out.returncode == 0, out.stderr[-3000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["num_envs"] == 8 and s["timesteps"] == 512 and s["training_collisions"] == 0
    assert s["training_cost_steps"] >= 0 and s["min_clearance"] >= 0.0
    logged = [np.load(c) for c in sorted((tmp_path / "qlog").glob("steps_*.npz"))]
    assert sum(len(z["q"]) for z in logged) == 512
    arms = np.concatenate([z["arm"] for z in logged])
    assert np.bincount(arms).tolist() == [64] * 8   # every arm's every step, once
    assert (tmp_path / "model.zip").stat().st_size > 0


@needs_sb3
def test_bad_config_is_one_line_and_exit_2(tmp_path):
    out = train_rl("algo=td3", f"hydra.run.dir={tmp_path}")
    assert out.returncode == 2, out.stderr[-2000:]
    lines = [ln for ln in out.stderr.splitlines() if ln.strip() and not ln.startswith("pybullet build")]
    assert len(lines) == 1 and lines[0] == "error: algo='td3': one of ['sac', 'ppo']", out.stderr


@pytest.mark.parametrize("override, message", [("env=Reach3d", "env='Reach3d'"), ("timesteps=0", "timesteps=0"),
                                               ("eval.heldout=-1", "eval.heldout=-1"),
                                               ("reward_scale=0", "reward_scale=0"),
                                               ("num_envs=0", "num_envs=0"),
                                               ("safety=shield", "safety='shield'"),
                                               ("env=ReachAvoidUnsafe,safety=stess",
                                                "safety=stess on env=ReachAvoidUnsafe")])
def test_bad_values_are_named(override, message):
    # the checks the entry point runs before anything is built (in-process: a subprocess costs ~10 s here)
    from hydra import compose, initialize_config_module

    from stess_torch.errors import ConfigError

    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        cfg = compose("rl", overrides=override.split(","))
    with pytest.raises(ConfigError, match=message.replace("(", r"\(")):
        check_config(cfg)


def test_unknown_key_is_named():
    assert unknown_key(["tiemsteps=5"]) == "tiemsteps=5: unknown key 'tiemsteps' (not in conf/rl.yaml)"
    assert unknown_key(["sac.batch_size=64", "eval.heldout=3", "hydra.run.dir=x", "-m"]) is None
