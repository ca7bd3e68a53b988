"""PoWER (time-invariant, docs/protocol.md#power-time-invariant): hand-worked updates, β rule, determinism, learning."""

import io
import math

import pytest
import torch

from stess_torch.learners import Exploration, PoWER
from stess_torch.policies import MLPPolicy, RBFPolicy, grid_centers

F64 = torch.float64


def t(x):
    return torch.tensor(x, dtype=F64)


def three_kernels():
    return RBFPolicy(t([[0.0], [1.0], [2.0]]), out_dim=1)


# ------------------------------------------------------------------ the update
def test_per_step_update_by_hand():
    """3 kernels, 1 output, K = 2 best of 3 initial roll-outs, then one more roll-out."""
    pol = three_kernels()
    learner = PoWER(pol, gamma=1.0, n_initial=3, n_best_importance=2, n_best_beta=2, seed=0)
    zero = torch.zeros(3, dtype=F64)
    # Absolute perturbed parameters (base 0 + noise); kernel 2 is never the most active.
    A = Exploration(base=zero, noise=t([0.2, -0.4, 7.0]))
    B = Exploration(base=zero, noise=t([-0.1, 0.6, -5.0]))
    C = Exploration(base=zero, noise=t([1.0, 1.0, 1.0]))
    assert learner.tell(A, returns_to_go=t([3.0, 2.0, 1.0]), most_active=[0, 0, 1]) is False  # return 3
    assert learner.tell(B, returns_to_go=t([1.5, 1.0, 0.5]), most_active=[0, 1, 1]) is False  # return 1.5
    # return 1, not in the 2 best
    assert learner.tell(C, returns_to_go=t([1.0, 0.5, 0.25]), most_active=[0, 0, 0]) is True
    # kernel 0: A active at Q = 3, 2 -> weight 5; B at Q = 1.5 -> weight 1.5
    theta0 = (5 * 0.2 + 1.5 * -0.1) / (5 + 1.5)
    # kernel 1: A at Q = 1 -> weight 1; B at Q = 1, 0.5 -> weight 1.5
    theta1 = (1 * -0.4 + 1.5 * 0.6) / (1 + 1.5)
    expected = [theta0, theta1, 0.0]
    assert learner.theta.tolist() == pytest.approx(expected, abs=1e-15)
    assert pol.get_flat().tolist() == pytest.approx(expected, abs=1e-15)  # written back into the policy
    assert learner.best_rollouts == [(A.index, 3.0), (B.index, 1.5)]

    # D starts from the updated theta and only ever activates kernel 1; its return 4 displaces B.
    base = learner.theta
    D = Exploration(base=base, noise=t([0.3, 0.5, 2.0]), index=3)
    assert learner.tell(D, returns_to_go=t([4.0, 3.0, 2.0]), most_active=[1, 1, 1]) is True
    # kernel 0: only A (weight 5) -> theta0 + 5 (0.2 - theta0) / 5 = 0.2; D's noise on kernel 0 is ignored.
    # kernel 1: D weight 9 at theta1 + 0.5, A weight 1 at -0.4, both relative to the current theta1.
    new1 = theta1 + (9 * ((theta1 + 0.5) - theta1) + 1 * (-0.4 - theta1)) / (9 + 1)
    assert learner.theta.tolist() == pytest.approx([0.2, new1, 0.0], abs=1e-15)
    assert learner.n_updates == 2 and learner.history == [3.0, 1.5, 1.0, 4.0]
    assert learner.best_return == 4.0


def test_episodic_update_by_hand_for_mlp():
    pol = MLPPolicy(1, 1, hidden=(2,))  # P = 2 + 2 + 2 + 1 = 7
    theta0 = pol.get_flat()
    learner = PoWER(pol, gamma=0.1, n_initial=2, n_best_importance=2, n_best_beta=2)
    assert learner.weighting == "episodic"
    e1 = [0.1, -0.2, 0.3, 0.0, 0.5, -0.5, 1.0]
    e2 = [-0.3, 0.1, 0.0, 0.2, 0.1, 0.4, -1.0]
    X1 = Exploration(base=theta0, noise=t(e1))
    X2 = Exploration(base=theta0, noise=t(e2))
    learner.tell(X1, episode_return=0.6)
    learner.tell(X2, episode_return=0.2)
    expected = [th + (0.6 * a + 0.2 * b) / (0.6 + 0.2) for th, a, b in zip(theta0.tolist(), e1, e2, strict=True)]
    assert learner.theta.tolist() == pytest.approx(expected, abs=1e-15)


def test_k_best_equal_to_one_copies_active_rows_of_best():
    pol = three_kernels()
    learner = PoWER(pol, gamma=1.0, n_initial=2, n_best_importance=1)
    zero = torch.zeros(3, dtype=F64)
    learner.tell(Exploration(zero, t([1.0, 2.0, 3.0])), returns_to_go=t([0.5, 0.5]), most_active=[0, 1])
    learner.tell(Exploration(zero, t([4.0, 5.0, 6.0])), returns_to_go=t([0.9, 0.1]), most_active=[2, 2])
    assert learner.theta.tolist() == [0.0, 0.0, 6.0]


def test_empty_update_rows_stay_and_zero_weights_do_not_divide():
    pol = three_kernels()
    learner = PoWER(pol, gamma=1.0, n_initial=1, n_best_importance=5)
    learner.tell(Exploration(torch.zeros(3, dtype=F64), t([1.0, 1.0, 1.0])), returns_to_go=t([0.0, 0.0]),
                 most_active=[0, 1])
    assert learner.theta.tolist() == [0.0, 0.0, 0.0]


def test_memory_window_lets_a_stale_best_expire():
    """K = 1, window 2: the best roll-out steers θ until two later ones push it out of the window."""
    pol = three_kernels()
    zero = torch.zeros(3, dtype=F64)
    full = PoWER(pol, gamma=1.0, n_initial=1, n_best_importance=1)
    windowed = PoWER(three_kernels(), gamma=1.0, n_initial=1, n_best_importance=1, memory=2)
    rollouts = [(t([5.0, 0.0, 0.0]), 0.9), (t([1.0, 0.0, 0.0]), 0.3), (t([2.0, 0.0, 0.0]), 0.5)]
    seen = []
    for noise, r in rollouts:
        for learner in (full, windowed):
            learner.tell(Exploration(zero, noise), returns_to_go=t([r]), most_active=[0])
        seen.append((full.theta[0].item(), windowed.theta[0].item()))
    # After 1 and 2 roll-outs both hold the 0.9 one; the third pushes it out of the window of 2,
    # where the best is then the 0.5 one.
    assert seen == [(5.0, 5.0), (5.0, 5.0), (5.0, 2.0)]
    assert windowed.best_rollouts == [(0, 0.5)]
    # β looks over the same window: the 2 last returns.
    assert windowed.beta == pytest.approx(1.0 / (0.5**2 + 0.3**2))
    assert full.beta == pytest.approx(1.0 / (0.9**2 + 0.5**2 + 0.3**2))


def test_memory_window_state_dict_round_trip_and_bad_values():
    pol = three_kernels()
    a = PoWER(pol, gamma=1.0, n_initial=2, n_best_importance=2, memory=3, seed=4)
    for r in [0.9, 0.1, 0.4, 0.6]:
        a.tell(a.ask(), returns_to_go=t([r]), most_active=[1])
    b = PoWER(three_kernels(), gamma=1.0, n_initial=2, n_best_importance=2)
    b.load_state_dict(a.state_dict())
    assert b.memory == 3 and b.best_rollouts == a.best_rollouts
    for learner in (a, b):
        learner.tell(learner.ask(), returns_to_go=t([0.2]), most_active=[1])
    assert torch.equal(a.theta, b.theta) and a.best_rollouts == b.best_rollouts
    with pytest.raises(ValueError, match="memory"):
        PoWER(three_kernels(), gamma=1.0, n_best_importance=5, memory=3)
    with pytest.raises(ValueError, match="beta_max"):
        PoWER(three_kernels(), gamma=1.0, beta_max=0.0)


def test_beta_max_caps_beta():
    learner = PoWER(three_kernels(), gamma=1.0, n_initial=1, n_best_beta=1, beta_max=2.0)
    learner.tell(learner.ask(), returns_to_go=t([0.1]), most_active=[0])
    assert learner.beta == 2.0  # 1 / 0.1² = 100, capped
    learner.tell(learner.ask(), returns_to_go=t([0.9]), most_active=[0])
    assert learner.beta == pytest.approx(1.0 / 0.81)  # below the cap: the paper's rule


# ------------------------------------------------------------------ noise and β
def test_initial_rollouts_beta_one_around_zero_then_beta_rule():
    pol = three_kernels()
    learner = PoWER(pol, gamma=0.5, n_initial=4, n_best_importance=2, n_best_beta=3, seed=1)
    returns = [0.5, 0.2, 0.8, 0.1]
    for i, r in enumerate(returns):
        e = learner.ask()
        assert e.beta == 1.0 and torch.equal(e.base, torch.zeros(3, dtype=F64)) and e.index == i
        updated = learner.tell(e, returns_to_go=t([r, r]), most_active=[0, 1])
        assert updated is (i == 3)
    assert learner.beta == pytest.approx(1.0 / (0.8**2 + 0.5**2 + 0.2**2))
    e = learner.ask()
    assert e.beta == pytest.approx(1.0 / 0.93)
    assert not torch.equal(e.base, torch.zeros(3, dtype=F64))  # drawn around the updated theta
    learner.tell(e, returns_to_go=t([0.9]), most_active=[2])
    assert learner.beta == pytest.approx(1.0 / (0.9**2 + 0.8**2 + 0.5**2))
    assert learner.history == [0.5, 0.2, 0.8, 0.1, 0.9]


def test_noise_variance_is_gamma_times_beta_per_output():
    pol = RBFPolicy(grid_centers([0], [1], [50]), out_dim=2)
    gamma = t([0.04, 0.25])
    learner = PoWER(pol, gamma=gamma, n_initial=0, seed=2)
    noise = torch.stack([learner.ask().noise for _ in range(400)]).view(400 * 50, 2)  # rows: kernels, cols: outputs
    assert noise.var(dim=0).tolist() == pytest.approx([0.04, 0.25], rel=0.05)
    assert noise.mean(dim=0).abs().max() < 0.02
    # With returns told, the variance scales by beta = 1/sum(r^2) over the best n_best_beta = 10.
    learner = PoWER(pol, gamma=gamma, n_initial=0, n_best_beta=10, seed=3)
    learner.history = [0.5] * 10  # beta = 1 / (10 * 0.25) = 0.4
    noise = torch.stack([learner.ask().noise for _ in range(400)]).view(-1, 2)
    assert noise.var(dim=0).tolist() == pytest.approx([0.04 * 0.4, 0.25 * 0.4], rel=0.05)


def test_gamma_per_output_on_mlp_and_bad_shapes():
    pol = MLPPolicy(2, 2, hidden=(3,))
    learner = PoWER(pol, gamma=[1.0, 3.0])
    g = learner.gamma
    # Last layer: weight rows (3 each) then bias, per output; hidden layer gets the mean, 2.
    assert g[-8:].tolist() == [1.0, 1.0, 1.0, 3.0, 3.0, 3.0, 1.0, 3.0]
    assert (g[:-8] == 2.0).all()
    assert PoWER(pol, gamma=torch.arange(pol.n_params, dtype=F64)).gamma[5].item() == 5.0
    with pytest.raises(ValueError, match="gamma"):
        PoWER(pol, gamma=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="gamma"):
        PoWER(pol, gamma=-1.0)


# ---------------------------------------------------------------- exploration.act
def test_act_perturbs_only_most_active_kernel_and_records_it():
    pol = three_kernels()
    pol.set_flat(t([1.0, 2.0, 3.0]))
    E = t([0.5, -1.0, 10.0])
    exp = Exploration(base=pol.get_flat(), noise=E)
    for x, k in ((0.1, 0), (1.2, 1), (0.9, 1)):
        phi = pol.activations(t([x]))
        unperturbed = float(phi @ t([1.0, 2.0, 3.0]))
        y = exp.act(pol, t([x]))
        assert y.shape == (1,)
        # Only kernel k's row is theta + E, so y = y(x; theta) + phi_k(x) E_k.
        assert y.item() == pytest.approx(unperturbed + float(phi[k]) * E[k].item(), rel=1e-12)
    assert exp.most_active.tolist() == [0, 1, 1]
    assert pol.get_flat().tolist() == [1.0, 2.0, 3.0]  # act never touches the policy
    with pytest.raises(ValueError, match="record=False"):
        exp.act(pol, t([[0.1], [0.2]]))
    assert exp.act(pol, t([[0.1], [1.9]]), record=False).shape == (2, 1)
    assert exp.n_steps == 3


def test_act_on_mlp_uses_all_noise():
    pol = MLPPolicy(2, 1, hidden=(4,))
    learner = PoWER(pol, gamma=0.3, n_initial=2, seed=0)
    exp = learner.ask()
    x = t([0.2, -0.1])
    assert torch.allclose(exp.act(pol, x), pol.forward_flat(x, exp.params))
    assert exp.act(pol, x).abs().item() > 0


def test_tell_validates_inputs():
    pol = three_kernels()
    learner = PoWER(pol, gamma=1.0, n_initial=2)
    exp = learner.ask()
    exp.act(pol, t([0.0]))
    with pytest.raises(ValueError, match="1 steps but returns_to_go has 2"):
        learner.tell(exp, returns_to_go=t([1.0, 1.0]))
    with pytest.raises(ValueError, match=">= 0"):
        learner.tell(exp, returns_to_go=t([-1.0]))
    with pytest.raises(ValueError, match="returns_to_go"):
        learner.tell(exp, episode_return=1.0)
    with pytest.raises(ValueError, match=r"\[0, 3\)"):
        learner.tell(exp, returns_to_go=t([1.0]), most_active=[3])
    assert learner.history == []
    learner.tell(exp, returns_to_go=t([0.7]))  # recorded steps used, episode return = Q_0
    assert learner.history == [0.7]


# ------------------------------------------------------------ determinism, state
def _loop(learner, pol, n, x0=0.0):
    """A tiny roll-out loop (3 steps) whose returns depend on the noise."""
    for _ in range(n):
        exp = learner.ask()
        x, rewards = t([x0]), []
        for _ in range(3):
            v = exp.act(pol, x)
            x = x + 0.5 * v
            rewards.append(math.exp(-((x.item() - 1.5) ** 2)))
        q = torch.tensor(rewards, dtype=F64).flip(0).cumsum(0).flip(0)
        learner.tell(exp, returns_to_go=q)


def test_same_seed_same_run_other_seed_differs():
    runs = []
    for seed in (7, 7, 8):
        pol = three_kernels()
        learner = PoWER(pol, gamma=0.5, n_initial=3, n_best_importance=2, n_best_beta=3, seed=seed)
        _loop(learner, pol, 12)
        runs.append((learner.theta, learner.history))
    assert torch.equal(runs[0][0], runs[1][0]) and runs[0][1] == runs[1][1]
    assert not torch.equal(runs[0][0], runs[2][0])


def test_state_dict_round_trip_continues_identically():
    pol_a = three_kernels()
    a = PoWER(pol_a, gamma=0.5, n_initial=3, n_best_importance=2, n_best_beta=3, seed=11)
    _loop(a, pol_a, 6)
    buf = io.BytesIO()
    torch.save(a.state_dict(), buf)
    buf.seek(0)

    pol_b = three_kernels()
    b = PoWER(pol_b, gamma=9.0, n_initial=3, n_best_importance=2, n_best_beta=3, seed=0)  # other seed and gamma
    b.load_state_dict(torch.load(buf, weights_only=True))   # PoWER state: tensors and numbers only
    assert torch.equal(pol_b.get_flat(), pol_a.get_flat())
    _loop(a, pol_a, 6)
    _loop(b, pol_b, 6)
    assert torch.equal(a.theta, b.theta) and a.history == b.history and a.best_rollouts == b.best_rollouts
    # the resumed learner also knows which roll-outs the last update used (else it would update once more)
    assert a.n_updates == b.n_updates and 0 < a.n_updates <= 10
    with pytest.raises(ValueError, match="parameters"):
        PoWER(RBFPolicy(t([[0.0], [1.0]]), 1), gamma=1.0).load_state_dict(a.state_dict())



def test_update_is_skipped_while_the_k_best_stay_the_same():
    """θ is the weighted mean of the K best, a fixed point: a roll-out that does not enter
    them leaves θ bit for bit (no update, tell returns False); one that does moves it."""
    pol = three_kernels()
    learner = PoWER(pol, gamma=1.0, n_initial=3, n_best_importance=2, n_best_beta=2, seed=0)
    zero = torch.zeros(3, dtype=F64)
    for noise, ret in (([0.2, -0.4, 7.0], 3.0), ([-0.1, 0.6, -5.0], 1.5), ([1.0, 1.0, 1.0], 1.0)):
        learner.tell(Exploration(base=zero, noise=t(noise)), returns_to_go=t([ret, ret / 2, ret / 4]),
                     most_active=[0, 0, 1])
    assert learner.n_updates == 1
    theta = learner.theta
    worse = Exploration(base=theta, noise=t([5.0, 5.0, 5.0]), index=3)
    assert learner.tell(worse, returns_to_go=t([0.5, 0.2, 0.1]), most_active=[0, 1, 1]) is False
    assert torch.equal(learner.theta, theta) and learner.n_updates == 1
    # Recomputing it would have moved θ by rounding only: the skip changes nothing else.
    best = learner._k_best()
    w = torch.stack([m.weights for m in best])[:, learner._groups]
    mean = (w * torch.stack([m.params for m in best])).sum(0) / w.sum(0)
    torch.testing.assert_close(theta[:2], mean[:2], atol=1e-15, rtol=0)
    better = Exploration(base=theta, noise=t([0.1, 0.1, 0.1]), index=4)
    assert learner.tell(better, returns_to_go=t([4.0, 3.0, 2.0]), most_active=[1, 1, 1]) is True
    assert learner.n_updates == 2 and not torch.equal(learner.theta, theta)


# --------------------------------------------------------------------- learning
def _point_return(act, x0=0.1, target=0.8, T=40, dt=0.05, alpha1=0.001, alpha2=10.0):
    """A 1-D point with xdot = y(x); reward as in eq. 8: step exp(-a1|xdot|), terminal also exp(-a2 d^2).

    Episode return: terminal factor x mean step reward (docs/protocol.md#calibration);
    reward-to-go Q_t: terminal factor x mean of the step rewards from t on.
    """
    x, steps = t([x0]), []
    with torch.no_grad():
        for _ in range(T):
            v = act(x)
            x = x + dt * v
            steps.append(math.exp(-alpha1 * v.abs().sum().item()))
    terminal = math.exp(-alpha2 * (x.item() - target) ** 2)
    r = torch.tensor(steps, dtype=F64)
    q = terminal * r.flip(0).cumsum(0).flip(0) / torch.arange(T, 0, -1, dtype=F64)
    return terminal * r.mean().item(), q


@pytest.mark.parametrize(
    "make_policy, gamma",
    [
        (lambda: RBFPolicy(grid_centers([0.0], [1.0], [7]), out_dim=1), 0.1),
        (lambda: MLPPolicy(1, 1, hidden=(16, 16), input_shift=0.5, input_scale=0.5), 0.01),
    ],
    ids=["rbf", "mlp"],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_learning_improves_return(make_policy, gamma, seed):
    pol = make_policy()
    learner = PoWER(pol, gamma=gamma, n_initial=15, n_best_importance=5, n_best_beta=10, seed=seed)
    initial, _ = _point_return(pol)
    for _ in range(100):
        exp = learner.ask()
        ret, q = _point_return(lambda x, exp=exp: exp.act(pol, x))
        learner.tell(exp, returns_to_go=q, episode_return=ret)
    final, _ = _point_return(pol)
    # Zero policy: the point stays 0.7 from the target, return exp(-10 * 0.49) ~ 0.007.
    assert initial == pytest.approx(math.exp(-10 * 0.49), rel=1e-9)
    assert final > 0.5, (initial, final, learner.best_return)
    # 86 roll-outs after the initial ones; only those that changed the K best move θ
    assert learner.n_rollouts == 100 and 0 < learner.n_updates <= 86
