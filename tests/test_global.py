"""Global (context-conditioned) policies: a short training beats the zero policy on held-out targets."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_module

from stess_torch.experiments.global_reach import GlobalReachRunner, plane_frame
from stess_torch.runs.kinds import runner_class

CONF = "stess_torch.conf"   # the configs ship inside the package


def compose_cfg(*overrides):
    with initialize_config_module(CONF, version_base="1.3"):
        return compose("config", overrides=list(overrides))


SHORT = ("learner=gradient", "policy=mlp", "trials=1", "exp.episodes=3", "exp.heldout=4", "exp.horizon_s=0.8",
         "progress=false", "learner.lr=0.03", "policy.hidden=[32,32]")


def test_routing_and_validation():
    # The exp file selects the gradient learner and the MLP itself; the command line can still swap them.
    assert runner_class(compose_cfg("exp=reach2d_global")) is GlobalReachRunner
    with pytest.raises(ValueError, match="learner=gradient"):
        GlobalReachRunner(compose_cfg("exp=reach2d_global", "learner=power"), "/nonexistent")
    with pytest.raises(ValueError, match="policy=mlp"):
        GlobalReachRunner(compose_cfg("exp=reach2d_global", "policy=rbf"), "/nonexistent")


def test_brief_training_beats_zero_policy_on_heldout(tmp_path):
    cfg = compose_cfg("exp=reach2d_global", *SHORT, "exp.updates=4", "exp.eval_every=100")
    runner = GlobalReachRunner(cfg, tmp_path)
    # The zero policy (the MLP's last layer starts at 0) leaves the hand where it starts.
    zero = runner.evaluate(runner.trials)[0][0]
    runner.heldout_collisions = 0
    s = runner.run()
    trained = np.load(tmp_path / "trial_00" / "heldout.npz")["final_distance"]
    assert np.median(trained) < 0.8 * np.median(zero), (np.median(trained), np.median(zero))
    assert s["heldout_collisions"] == 0 and s["training_collisions"] == 0
    assert s["training_rollouts"] == 12 and s["episodes_per_update"] == 3
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert {"heldout_success_rate", "heldout_collisions"} <= set(saved)
    # Held-out targets lie in the configured region of the plane, and are not training targets.
    ho = torch.as_tensor(np.load(tmp_path / "trial_00" / "heldout.npz")["targets"])
    lo, hi = torch.tensor(list(cfg.exp.targets.lower)), torch.tensor(list(cfg.exp.targets.upper))
    assert ((ho >= lo) & (ho <= hi)).all()


def test_plane_frame_inverts_plane_coordinates():
    cfg = compose_cfg("exp=reach2d_global", *SHORT)
    runner = GlobalReachRunner(cfg, "/nonexistent")
    o, u, v = plane_frame(runner.setup)
    c = torch.tensor([[0.1, -0.2], [0.25, -0.17]], dtype=torch.float64)
    world = o + c[:, :1] * u + c[:, 1:] * v
    assert torch.allclose(runner.setup.to_state(world), c, atol=1e-12)
    assert torch.allclose(runner.setup.plane.signed_distance(world), torch.zeros(2, dtype=torch.float64), atol=1e-12)


def test_context_mlp_policy_features_and_bounds():
    from stess_torch.policies import ContextMLPPolicy

    pol = ContextMLPPolicy(2, 2, 2, hidden=(8,), output_scale=0.3, state_shift=[0.1, -0.1], state_scale=[0.2, 0.2])
    xc = torch.randn(5, 4, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    assert pol.in_dim == 4 and torch.equal(pol(xc), torch.zeros(5, 2, dtype=torch.float64))   # 0 at start
    with torch.no_grad():
        for p in pol.parameters():
            p.normal_(0.0, 10.0)
    y = pol(xc)
    assert y.shape == (5, 2) and (y.abs() <= 0.3).all()
    # Only the relative part is shared by (x, c) and (x + δ, c + δ): with the first two feature
    # blocks' weights zeroed the output is translation invariant.
    with torch.no_grad():
        pol.net[0].weight[:, :4] = 0.0
    shift = torch.tensor([[0.05, -0.02, 0.05, -0.02]], dtype=torch.float64)
    assert torch.allclose(pol(xc), pol(xc + shift), atol=1e-12)
    with pytest.raises(ValueError, match="context_dim"):
        ContextMLPPolicy(2, 3, 2)
