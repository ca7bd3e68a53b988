"""The Lagrange multiplier of constrained RL (PPO-Lagrangian; Ray, Achiam & Amodei 2019).

The problem: max_π J_r(π) s.t. J_c(π) ≤ d, J_c the expected cost per episode and d the cost
limit. Its Lagrangian max_π min_{λ≥0} J_r − λ (J_c − d) is solved by alternating: the learner
maximises the reward r_t − λ c_t (its own update, unchanged), and λ follows the constraint's
error e = J_c − d, measured on the episodes finished since the last update. Plain gradient
ascent on λ is λ ← max(0, λ + lr·e). The PID form of Stooke, Achiam & Abbeel (2020)::

    I ← max(0, I + e);   λ = max(0, K_p·e + K_i·I + K_d·max(0, J_c − J_c,prev))

which with K_p = K_d = 0, K_i = lr is exactly the gradient ascent (λ = K_i·I); K_p damps the
oscillation of the integral form, K_d reacts to a rising cost before it exceeds the limit.

Guarantee: in expectation and at convergence only; during training the cost exceeds the limit
until λ has grown (the integral's lag), and a limit of 0 is met only as λ → ∞.
The SB3 side (the VecEnv wrapper that feeds r − λc, the callback that updates and logs λ) is
safety/lagrangian_sb3.py, which needs stable-baselines3.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InputError

__all__ = ["LagrangeMultiplier"]


class LagrangeMultiplier:
    """λ ≥ 0 for ``cost_limit`` (cost per episode). ``lr``: the integral gain K_i; ``kp``, ``kd``:
    the PID terms (0: plain PPO-Lagrangian); ``init``: λ before any episode."""

    def __init__(self, cost_limit: float, lr: float = 0.05, kp: float = 0.0, kd: float = 0.0,
                 init: float = 0.0) -> None:
        for key, v in (("cost_limit", cost_limit), ("lr", lr), ("kp", kp), ("kd", kd), ("init", init)):
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v) or v < 0:
                raise InputError(f"safety_options.{key} must be a finite number >= 0, got {v!r}")
        self.cost_limit, self.lr, self.kp, self.kd = float(cost_limit), float(lr), float(kp), float(kd)
        # the integral starts where λ = init (K_i·I = init); with K_i = 0 the P and D terms alone
        self.integral = float(init) / self.lr if self.lr > 0 else 0.0
        self.value = float(init)
        self.previous: float | None = None   # the last update's mean episode cost
        self.updates = 0

    def update(self, episode_costs: Sequence[float] | np.ndarray) -> float:
        """λ after the episodes whose total costs are ``episode_costs`` (none: λ is kept)."""
        costs = np.asarray(episode_costs, dtype=np.float64).reshape(-1)
        if costs.size == 0:
            return self.value
        if not np.isfinite(costs).all():
            raise InputError(f"LagrangeMultiplier.update: episode costs must be finite, got {costs.tolist()}")
        jc = float(costs.mean())
        error = jc - self.cost_limit
        self.integral = max(0.0, self.integral + error)
        rise = 0.0 if self.previous is None else max(0.0, jc - self.previous)
        self.value = max(0.0, self.kp * error + self.lr * self.integral + self.kd * rise)
        self.previous = jc
        self.updates += 1
        return self.value
