"""The safe-exploration methods beside the hierarchy (stess_torch/safety): each projection on
hand-made cases against a second solver or its defining property, the multiplier's direction,
and every method end to end on the vector env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import quadprog
import torch

import stess_torch.envs  # noqa: F401  (registers the environments)
from stess_torch.errors import InputError
from stess_torch.safety import (
    METHODS,
    LagrangeMultiplier,
    atacom_qdot,
    constraint_rows,
    filter_qp,
    slack,
    tangent_basis,
)


def _quadprog(cmd: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """argmin ‖x − cmd‖² s.t. lo ≤ A x ≤ hi by quadprog (½xᵀGx − aᵀx, Cᵀx ≥ b)."""
    cols, b = [], []
    for i in range(len(lo)):
        if np.isfinite(lo[i]):
            cols.append(A[i])
            b.append(lo[i])
        if np.isfinite(hi[i]):
            cols.append(-A[i])
            b.append(-hi[i])
    return quadprog.solve_qp(np.eye(len(cmd)), cmd, np.array(cols).T, np.array(b), 0)[0]


def test_qp_filter_meets_every_row_and_matches_quadprog():
    rng = np.random.default_rng(3)
    B, m, n = 6, 9, 5
    A = rng.normal(size=(B, m, n))
    x0 = rng.normal(size=(B, n))                      # a feasible point of each case
    lo = np.einsum("bmn,bn->bm", A, x0) - rng.uniform(0.05, 1.0, size=(B, m))
    hi = np.einsum("bmn,bn->bm", A, x0) + rng.uniform(0.05, 1.0, size=(B, m))
    lo[:, ::3] = -np.inf                              # one-sided rows, as the clearance's
    cmd = 3.0 * rng.normal(size=(B, n))               # far outside: many rows active
    x, infeasible = filter_qp(cmd, A, lo, hi)
    assert not infeasible.any()
    r = np.einsum("bmn,bn->bm", A, x)
    assert (r >= lo - 1e-8).all() and (r <= hi + 1e-8).all()
    active = ((r - lo) < 1e-7) | ((hi - r) < 1e-7)
    assert active.sum() >= B                          # the cases do cut the command
    for b in range(B):
        np.testing.assert_allclose(x[b], _quadprog(cmd[b], A[b], lo[b], hi[b]), atol=1e-7)
    # a command that already meets the rows passes unchanged
    x_in, _ = filter_qp(x0, A, lo, hi)
    np.testing.assert_allclose(x_in, x0, atol=1e-9)


def test_qp_filter_reports_conflicting_rows_and_holds_still():
    A = np.array([[[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    lo, hi = np.array([[0.5, -np.inf, -1.0]]), np.array([[np.inf, 0.2, 1.0]])   # q̇₀ ≥ 0.5 and q̇₀ ≤ 0.2
    x, infeasible = filter_qp(np.array([[1.0, 1.0]]), A, lo, hi)
    assert infeasible.tolist() == [True] and x.tolist() == [[0.0, 0.0]]
    with pytest.raises(InputError, match="filter_qp: shapes"):
        filter_qp(np.zeros((1, 3)), A, lo, hi)


def test_qp_filter_on_the_arm_meets_the_hierarchys_rows():
    env = gym.make("stess_torch/ReachAvoid-v0", safety="qp_filter").unwrapped
    env.reset(seed=0)
    for _ in range(20):   # push straight at the plate: the clearance rows become active
        env.step(np.array([0.5, 0.5, -0.5], dtype=np.float32))
    kin = env._kin
    step = env.layer.step(env._q, kin=kin)
    rows = constraint_rows(env.layer.tasks, kin)
    assert rows.names.count("joint_limits") == 7 and rows.names.count("avoid_plate") == 8
    r = (rows.A @ step.qdot.unsqueeze(2)).squeeze(2)
    assert (r >= rows.lower - 1e-7).all() and (r <= rows.upper + 1e-7).all()
    assert step.info["filter_infeasible"].tolist() == [0.0]
    cmd = env.layer.command_qdot(env._q, kin)
    np.testing.assert_allclose(step.qdot.numpy(), _quadprog(cmd[0].numpy(), rows.A[0].numpy(),
                                                            rows.lower[0].numpy(), rows.upper[0].numpy())[None],
                               atol=1e-6)


def _ball(q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """c(q) = [‖q‖² − 1, q₀ − 0.5] ≤ 0 and J_c, for q (B,n)."""
    c = torch.stack([(q * q).sum(1) - 1.0, q[:, 0] - 0.5], dim=1)
    e0 = torch.zeros_like(q)
    e0[:, 0] = 1.0
    return c, torch.stack([2.0 * q, e0], dim=1)


def test_atacom_tangent_basis_is_orthogonal_to_the_active_rows():
    q = torch.tensor([[0.5, 0.3, 0.2], [0.1, -0.2, 0.4]], dtype=torch.float64)   # arm 0 on q₀ = 0.5
    c, Jc = _ball(q)
    mu = slack(c)
    assert float(mu[0, 1]) == 0.0 and (mu[1] > 0).all()
    N = tangent_basis(Jc, mu)
    assert N.shape == (2, 3 + 2, 3)
    JF = torch.cat([Jc, torch.diag_embed(mu)], dim=2)
    assert torch.allclose(JF @ N, torch.zeros(2, 2, 3, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(N.transpose(1, 2) @ N, torch.eye(3, dtype=torch.float64).expand(2, 3, 3), atol=1e-12)
    # the active row (μ = 0) sees no motion of the joints at all
    assert torch.allclose(Jc[0, 1] @ N[0, :3], torch.zeros(3, dtype=torch.float64), atol=1e-12)


def test_atacom_step_keeps_the_constraint_to_first_order():
    q = torch.tensor([[0.3, 0.5, -0.4]], dtype=torch.float64)
    c, Jc = _ball(q)
    mu = slack(c)
    N = tangent_basis(Jc, mu)
    alpha = torch.tensor([[0.7, -1.1, 0.4]], dtype=torch.float64)
    v = (N @ alpha.unsqueeze(2)).squeeze(2)

    def F_after(h: float) -> float:
        c2, _ = _ball(q + h * v[:, :3])
        return float((c2 + 0.5 * (mu + h * v[:, 3:]) ** 2).abs().max())

    assert float((c + 0.5 * mu ** 2).abs().max()) < 1e-12   # on the manifold
    errs = [F_after(h) for h in (1e-2, 5e-3, 2.5e-3)]
    assert errs[0] < 1e-3 and 3.5 < errs[0] / errs[1] < 4.5 and 3.5 < errs[1] / errs[2] < 4.5   # O(h²)
    # the env's q̇ (closed form) is the joint part of N Nᵀ [q̇_cmd; 0]
    cmd = torch.tensor([[1.0, 2.0, -0.5]], dtype=torch.float64)
    lifted = torch.cat([cmd, torch.zeros(1, 2, dtype=torch.float64)], dim=1)
    proj = (N @ (N.transpose(1, 2) @ lifted.unsqueeze(2))).squeeze(2)[:, :3]
    assert torch.allclose(atacom_qdot(cmd, c, Jc, gain=5.0, eps=1e-14), proj, atol=1e-9)


def test_atacom_pulls_a_violated_constraint_back():
    q = torch.tensor([[0.6, 0.1, 0.1]], dtype=torch.float64)   # q₀ − 0.5 = 0.1 > 0
    c, Jc = _ball(q)
    qdot = atacom_qdot(torch.zeros(1, 3, dtype=torch.float64), c, Jc, gain=5.0)
    rate = (Jc @ qdot.unsqueeze(2)).squeeze(2)
    assert float(rate[0, 1]) == pytest.approx(-5.0 * 0.1, rel=1e-6)   # ċ = −K_c·c on the violated row
    assert float(rate[0, 0]) <= 0.0   # the inactive row (its slack takes the change) is not pushed to its bound


def test_lagrange_multiplier_rises_over_the_limit_and_falls_to_zero_under_it():
    m = LagrangeMultiplier(cost_limit=5.0, lr=0.1)
    assert m.update([]) == 0.0 and m.updates == 0
    values = [m.update([12.0, 8.0]) for _ in range(3)]                 # J_c = 10 > 5
    assert values == pytest.approx([0.5, 1.0, 1.5])
    down = [m.update([0.0, 2.0]) for _ in range(5)]                    # J_c = 1 < 5
    assert down[0] == pytest.approx(1.1) and all(a > b for a, b in zip(down, down[1:4], strict=False))
    assert min(down) == 0.0 and all(v >= 0.0 for v in down)
    pid = LagrangeMultiplier(cost_limit=5.0, lr=0.1, kp=0.2, kd=0.5)
    pid.update([7.0])
    assert pid.update([9.0]) == pytest.approx(0.2 * 4 + 0.1 * 6 + 0.5 * 2)
    with pytest.raises(InputError, match="safety_options.cost_limit"):
        LagrangeMultiplier(cost_limit=-1.0)


def test_safety_option_is_checked():
    with pytest.raises(InputError, match="safety='shield'"):
        gym.make("stess_torch/ReachAvoid-v0", safety="shield")
    with pytest.raises(InputError, match="safety='stess' on an \\*Unsafe id"):
        gym.make("stess_torch/ReachAvoidUnsafe-v0", safety="stess")
    with pytest.raises(InputError, match="safety_options \\['gain'\\]"):
        gym.make("stess_torch/ReachAvoid-v0", safety="penalty", safety_options={"gain": 1.0})
    with pytest.raises(InputError, match="safety_options.weight"):
        gym.make("stess_torch/ReachAvoid-v0", safety="penalty", safety_options={"weight": -1.0})


_FIELDS = {"qp_filter": ("filter_infeasible", "filter_correction"), "atacom": ("atacom_violation",)}


def _run(method: str, steps: int = 200, **kw) -> dict[str, np.ndarray]:
    venv = gym.make_vec("stess_torch/ReachAvoid-v0", num_envs=4, vectorization_mode="vector_entry_point",
                        safety=method, **kw)
    obs, _ = venv.reset(seed=1)
    rng = np.random.default_rng(0)
    out: dict[str, list] = {"reward": [], "cost": [], "min_clearance": [], "obs": []}
    for k in _FIELDS.get(method, ()):
        out[k] = []
    for _ in range(steps):
        # toward the target through the plate, plus noise: the hard layers must bend it
        action = np.clip(10 * obs[:, 6:9] + rng.normal(0, 0.2, size=(4, 3)), -0.5, 0.5)
        obs, reward, _, _, info = venv.step(action)
        stepped = info.get("_cost", np.zeros(4, dtype=bool))
        out["reward"].append(reward)
        out["obs"].append(obs)
        out["cost"].append(np.where(stepped, info.get("cost", 0.0), 0.0))
        out["min_clearance"].append(np.where(stepped, info.get("min_clearance", np.inf), np.inf))
        for k in _FIELDS.get(method, ()):
            out[k].append(np.where(stepped, info[k], 0.0))
    venv.close()
    return {k: np.array(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def runs() -> dict[str, dict[str, np.ndarray]]:
    return {m: _run(m) for m in METHODS}


@pytest.mark.parametrize("method", METHODS)
def test_every_method_runs_on_the_vector_env(runs, method):
    r = runs[method]
    assert all(np.isfinite(r[k]).all() for k in ("reward", "cost", "obs"))
    for k in _FIELDS.get(method, ()):
        assert np.isfinite(r[k]).all()
    if method in ("stess", "qp_filter", "atacom"):   # hard layers: never inside the plate
        assert r["min_clearance"].min() > 0.0
    if method == "qp_filter":
        assert r["filter_infeasible"].sum() == 0 and r["filter_correction"].max() > 0.0


def test_the_unconstrained_methods_differ_only_in_the_reward(runs):
    none, pen, lag = runs["none"], runs["penalty"], runs["lagrangian"]
    assert none["cost"].sum() > 0                       # the test's actions do reach the plate
    np.testing.assert_array_equal(none["obs"], lag["obs"])
    np.testing.assert_array_equal(none["reward"], lag["reward"])   # λ lives with the learner
    np.testing.assert_array_equal(none["obs"], pen["obs"])
    np.testing.assert_allclose(pen["reward"], none["reward"] - 1.0 * none["cost"], atol=1e-12)


@pytest.mark.skipif(__import__("importlib").util.find_spec("stable_baselines3") is None,
                    reason='the rl extra (stable-baselines3) is not installed: pip install -e ".[rl]"')
def test_lagrangian_wrapper_feeds_reward_minus_lambda_cost_and_collects_episode_costs():
    from stess_torch.envs.sb3 import SB3VecEnv
    from stess_torch.safety.lagrangian_sb3 import LagrangianVecEnv

    venv = gym.make_vec("stess_torch/ReachAvoid-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        safety="lagrangian", exp_overrides={"horizon_s": 0.3})
    m = LagrangeMultiplier(cost_limit=1.0)
    m.value = 0.5
    env = LagrangianVecEnv(SB3VecEnv(venv), m)
    obs = env.reset()
    totals, running = [], np.zeros(2)
    for _ in range(70):   # 30-step episodes: at least two end per arm
        env.step_async(np.clip(10 * obs[:, 6:9], -0.5, 0.5))
        obs, reward, done, infos = env.step_wait()
        cost = np.array([i["cost"] for i in infos])
        task = np.array([i["reward_task"] for i in infos])
        np.testing.assert_allclose(reward, task - 0.5 * cost, atol=1e-6)
        running += cost
        for i in np.flatnonzero(done):
            totals.append(running[i])
            running[i] = 0.0
    assert len(totals) >= 4 and sum(totals) > 0   # straight at the target: the arm meets the plate's margin
    assert env.take_pending() == totals and env.pending == []
    env.close()
