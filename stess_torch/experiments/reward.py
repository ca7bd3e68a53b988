"""Rewards of the paper: eq. 8 (reaching) and eq. 9 (grasping), and the returns PoWER weighs by."""

from __future__ import annotations

import torch

from ..errors import InputError


def reach_rewards(qdot: torch.Tensor, final_distance: torch.Tensor, alpha1: float, alpha2: float) -> torch.Tensor:
    """Eq. 8 per step: exp(−α1‖q̇_t‖₁), and at t = T also × exp(−α2 d²).

    qdot (B,T,n), final_distance (B,) -> rewards (B,T); differentiable in both.
    """
    r = torch.exp(-alpha1 * qdot.abs().sum(-1))
    # Out of place, so that autograd goes through it (the gradient learner's loss is built on it).
    r_T = r[:, -1] * torch.exp(-alpha2 * final_distance**2)
    return torch.cat([r[:, :-1], r_T.unsqueeze(1)], dim=1)


def grasp_reward(distance: torch.Tensor, failed: torch.Tensor, eta1: float, eta2: float) -> torch.Tensor:
    """Eq. 9: exp(−η1·d − η2·I), d the distance of the final gripper point to the
    object's principal axis, I = 1 for a failed grasp."""
    return torch.exp(-eta1 * distance - eta2 * failed.to(distance.dtype))


def returns(rewards: torch.Tensor, mode: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(Q (B,T), R (B,)): per-step returns Q_{j,t} that weight PoWER's update and the ranked return.

    ``reward_to_go``: Q_t = Σ_{s≥t} r_s / T (normalised by T so returns lie in
    [0, 1]); R = Q_0, the paper's literal reading.
    ``episodic``: R = r_T · mean_t r_t, the terminal reward scaled by the mean
    step reward, and Q_t = R at every step. The terminal term of eq. 8 is what
    measures success; in the reward-to-go it is diluted by the T−1 step terms
    (docs/protocol.md, "Calibration").
    """
    T = rewards.shape[1]
    if mode == "reward_to_go":
        q = rewards.flip(1).cumsum(1).flip(1) / T
        return q, q[:, 0]
    if mode == "episodic":
        R = rewards[:, -1] * rewards.mean(1)
        return R.unsqueeze(1).expand(-1, T).clone(), R
    raise InputError(f"exp.reward.returns must be 'reward_to_go' or 'episodic', got {mode!r}")
