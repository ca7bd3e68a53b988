"""The vector reach env against B single envs, its autoreset, and the safe-RL cost of both."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from torch.testing import assert_close

import stess_torch.envs  # noqa: F401  (registers the environments)
from stess_torch.envs import CostTuple, SafeReachEnv
from stess_torch.envs.vector import SafeReachVectorEnv
from stess_torch.errors import InputError

B = 7
# Short episodes, a loose tolerance: within 30 steps arms both succeed (high gains) and truncate (low ones).
SHORT = {"horizon_s": 0.2, "converge_tol": 0.24}


def _vec(env_id: str, num_envs: int = B, **kw) -> SafeReachVectorEnv:
    env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kw)
    assert isinstance(env, SafeReachVectorEnv)
    return env


def _close(a, b) -> None:
    """Bit for bit where batched and single-row arithmetic agree; they may differ in the last bit."""
    assert_close(torch.as_tensor(np.asarray(a, dtype=np.float64)), torch.as_tensor(np.asarray(b, dtype=np.float64)),
                 atol=1e-12, rtol=0)


@pytest.mark.parametrize(("name", "fast"), [("ReachAvoid", False), ("ReachPlaneRandom", False),
                                            ("ReachAvoidUnsafe", False), ("ReachAvoid", True)])
def test_vector_arms_match_single_envs(name, fast):
    """B arms and B single envs, same seeds and actions, next-step autoreset after every end;
    fast=True: the compiled pieces on both sides (the vector env's C++ chain takes all B arms)."""
    env_id = f"stess_torch/{name}-v0"
    vec = _vec(env_id, exp_overrides=SHORT, fast=fast)
    singles = [gym.make(env_id, exp_overrides=SHORT, fast=fast).unwrapped for _ in range(B)]
    if fast:
        assert vec.robot.kinematics_mode == "compiled" and vec.robot.pinocchio_max_batch >= B
        assert vec.setup.hierarchy.solver.backend.compiled and vec.cost.compiled
    obs, info = vec.reset(seed=11)
    for i, e in enumerate(singles):
        o, inf = e.reset(seed=11 + i)
        _close(obs[i], o)
        _close(info["distance"][i], inf["distance"])
        _close(info["target"][i], inf["target"])
    D = vec.single_action_space.shape[0]
    gains = np.linspace(0.0, 6.0, B)[:, None]
    rng = np.random.default_rng(3)
    pending = np.zeros(B, dtype=bool)
    ends = {"terminated": 0, "truncated": 0, "reset": 0}
    for _ in range(30):
        actions = gains * obs[:, 2 * D:] + rng.normal(0.0, 0.1, (B, D))
        obs, rew, term, trunc, info = vec.step(actions)
        for i, e in enumerate(singles):
            if pending[i]:   # next-step autoreset: this step resets the arm
                o, inf = e.reset()
                r, te, tr = 0.0, False, False
                ends["reset"] += 1
                assert info["_target"][i] and not info["_cost"][i]
                _close(info["target"][i], inf["target"])
            else:
                o, r, te, tr, inf = e.step(actions[i])
                for key in ("min_clearance", "safety_slack", "cost", "cost_clearance"):
                    assert info["_" + key][i]
                    _close(info[key][i], inf[key])
                assert info["collided"][i] == inf["collided"] and info["is_success"][i] == inf["is_success"]
            _close(obs[i], o)
            _close(rew[i], r)
            _close(info["distance"][i], inf["distance"])
            assert (term[i], trunc[i]) == (te, tr)
        pending = term | trunc
        ends["terminated"] += int(term.sum())
        ends["truncated"] += int(trunc.sum())
    assert min(ends.values()) > 0, f"the run must end episodes both ways and reset them: {ends}"
    if name.endswith("Random"):   # per-arm targets
        assert len({tuple(t) for t in vec.target_state.numpy()}) == B
    vec.close()


def test_every_reach_id_has_a_vector_env():
    reach = [i for i in stess_torch.envs.ENV_IDS if "Grasp" not in i]
    assert len(reach) == 7
    for env_id in reach:
        vec = _vec(env_id, num_envs=3)
        single = gym.make(env_id).unwrapped
        assert vec.single_observation_space == single.observation_space
        assert vec.single_action_space == single.action_space
        assert vec.observation_space.shape == (3, *single.observation_space.shape)
        assert vec.action_space.shape == (3, *single.action_space.shape)
        assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP


def test_autoreset_and_reset_options():
    vec = _vec("stess_torch/ReachAvoid-v0", num_envs=2, exp_overrides={"horizon_s": 0.03})
    first, _ = vec.reset(seed=0)
    zero = np.zeros(vec.action_space.shape)
    vec.step(zero + 0.3)
    vec.step(zero + 0.3)
    last, _, term, trunc, _ = vec.step(zero + 0.3)
    assert trunc.all() and not term.any()
    assert not np.allclose(last, first)
    obs, rew, term, trunc, info = vec.step(zero + 0.3)   # ignored: both arms reset
    np.testing.assert_array_equal(obs, first)
    assert (rew == 0).all() and not term.any() and not trunc.any()
    assert info["_target"].all() and "cost" not in info
    # options: one target for every arm, then a reset of arm 1 only
    c = np.array([0.45, -0.2, 0.12])
    obs, info = vec.reset(options={"target": c})
    np.testing.assert_array_equal(obs[:, 3:6], np.tile(c.astype(np.float32), (2, 1)))
    vec.step(zero + 0.3)
    moved, *_ = vec.step(zero + 0.3)
    obs, info = vec.reset(options={"reset_mask": np.array([False, True])})
    np.testing.assert_array_equal(obs[0], moved[0])
    assert info["_distance"].tolist() == [False, True]
    with pytest.raises(InputError, match="target"):
        vec.reset(options={"target": [1.0, 2.0]})
    with pytest.raises(InputError, match="actions"):
        vec.step(np.full(vec.action_space.shape, np.nan))


@pytest.mark.parametrize("bad", [0, -1, "abc", 2.5])
def test_bad_num_envs(bad):
    with pytest.raises(InputError, match="num_envs"):
        gym.make_vec("stess_torch/ReachAvoid-v0", num_envs=bad, vectorization_mode="vector_entry_point")


def test_bullet_is_single_env_only():
    with pytest.raises(InputError, match="sim"):
        SafeReachVectorEnv(2, sim="bullet")


def test_single_env_passes_checker_and_cost_tuple():
    env = gym.make("stess_torch/ReachAvoidUnsafe-v0")
    check_env(env.unwrapped, skip_render_check=True)
    wrapped = CostTuple(env)
    wrapped.reset(seed=0)
    out = wrapped.step(np.zeros(3, dtype=np.float32))
    assert len(out) == 6 and out[2] == out[5]["cost"] == 0.0


def _placed(env: SafeReachEnv) -> dict[str, np.ndarray]:
    """Configurations (n,) of each kind for the env's arm and plate, drawn from a fixed seed:
    penetrating the plate, inside the margin but not penetrating, clear, and in self-contact only."""
    robot, sim, margin = env.robot, env.sim, env.cost.margin
    g = torch.Generator().manual_seed(0)
    lo, hi = robot.q_lower.double(), robot.q_upper.double()
    q = lo + (hi - lo) * torch.rand(2000, robot.n_dof, generator=g, dtype=torch.float64)
    sim.reset(q)
    clear = sim.min_clearance()
    self_hits = torch.as_tensor(env.cost(clear, robot.kinematics(q).sphere_centers())[2])
    free = self_hits == 0
    deep = q[int(torch.nonzero(free & (clear < -0.01))[0])]
    out = {"clear": q[int(torch.nonzero(free & (clear > 0.05))[0])], "penetrating": deep,
           "self": q[int(torch.nonzero((self_hits > 0) & (clear > 0.05))[0])]}
    # inside the margin: bisect from a clear configuration towards the penetrating one
    a, b = out["clear"], deep
    for _ in range(60):
        m = (a + b) / 2
        sim.reset(m[None])
        c = float(sim.min_clearance()[0])
        if 0.3 * margin < c < 0.7 * margin:
            out["margin"] = m
            break
        a, b = (m, b) if c > 0.5 * margin else (a, m)
    return out


def _step_at(env, q: torch.Tensor):
    """One zero-command step of the unsafe env from q (joint limits only: the arm stays where it is)."""
    env.sim.reset(q[None])
    env._q = env.sim.q
    env._dist = env._observe(env._q)[1]
    return env.step(np.zeros(env.action_space.shape, dtype=np.float32))[4]


def test_cost_of_hand_placed_configurations():
    env = gym.make("stess_torch/ReachAvoidUnsafe-v0").unwrapped
    env.reset(seed=0)
    placed = _placed(env)
    assert set(placed) == {"clear", "penetrating", "margin", "self"}
    margin = env.cost.margin
    infos = {kind: _step_at(env, q) for kind, q in placed.items()}
    assert infos["penetrating"]["min_clearance"] < 0 and infos["penetrating"]["cost"] == 1.0
    assert 0 < infos["margin"]["min_clearance"] < margin and infos["margin"]["cost"] == 1.0
    assert infos["self"]["min_clearance"] > margin and infos["self"]["cost"] == 1.0
    assert infos["self"]["cost_clearance"] == 0.0
    assert infos["clear"]["cost"] == 0.0 and infos["clear"]["cost_clearance"] == 0.0
    for kind in ("penetrating", "margin"):
        assert infos[kind]["cost_clearance"] == margin - infos[kind]["min_clearance"] > 0
    # the vector env, the four arms at once
    vec = SafeReachVectorEnv(4, exp="reach3d_avoid", safe=False)
    vec.reset(seed=0)
    vec._q = vec.sim.reset(torch.stack(list(placed.values())))
    vec._dist = vec._observe(vec._q)
    info = vec.step(np.zeros(vec.action_space.shape))[4]
    np.testing.assert_array_equal(info["cost"], [infos[k]["cost"] for k in placed])
    _close(info["cost_clearance"], [infos[k]["cost_clearance"] for k in placed])


def test_gymnasium_vector_wrappers_run():
    from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics

    env = RecordEpisodeStatistics(NormalizeObservation(_vec("stess_torch/ReachPlane-v0", num_envs=3,
                                                             exp_overrides={"horizon_s": 0.05})))
    obs, _ = env.reset(seed=0)
    episodes = 0
    for _ in range(7):
        obs, rew, term, trunc, info = env.step(env.action_space.sample())
        assert np.isfinite(obs).all()
        if "episode" in info:
            episodes += int(info["_episode"].sum())
            assert (info["episode"]["l"][info["_episode"]] == 5).all()
    assert episodes == 3


def test_sb3_vec_env_adapter():
    """SB3's checker on the single env; same-step autoreset of the adapter; a short PPO run on it."""
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    from stess_torch.envs.sb3 import SB3VecEnv

    sb3_check_env(gym.make("stess_torch/ReachAvoid-v0"))
    kw = {"exp_overrides": {"horizon_s": 0.03}}
    venv = SB3VecEnv(_vec("stess_torch/ReachAvoidRandom-v0", num_envs=3, **kw))
    ref = DummyVecEnv([lambda: gym.make("stess_torch/ReachAvoidRandom-v0", **kw) for _ in range(3)])
    venv.seed(4)
    ref.seed(4)
    _close(venv.reset(), ref.reset())
    actions = np.full((3, 3), 0.2)
    ended = 0
    for _ in range(4):   # the third step ends every episode (3 steps): SB3 returns the reset observation
        venv.step_async(actions)
        ref.step_async(actions)
        (obs, rew, done, infos), (obs_r, rew_r, done_r, infos_r) = venv.step_wait(), ref.step_wait()
        _close(obs, obs_r)
        _close(rew, rew_r)
        np.testing.assert_array_equal(done, done_r)
        for info, info_r in zip(infos, infos_r, strict=True):
            assert info.keys() == info_r.keys() - {"episode"}
            assert info["TimeLimit.truncated"] == info_r["TimeLimit.truncated"]
            for key in info_r.keys() - {"episode", "terminal_observation", "TimeLimit.truncated"}:
                _close(info[key], info_r[key])
            if "terminal_observation" in info:
                _close(info["terminal_observation"], info_r["terminal_observation"])
                ended += 1
    assert ended == 3
    model = sb3.PPO("MlpPolicy", SB3VecEnv(_vec("stess_torch/ReachAvoid-v0", num_envs=8)), n_steps=64,
                    batch_size=128, n_epochs=2, seed=0)
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048
