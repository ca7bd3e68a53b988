"""PPO-/SAC-Lagrangian with stable-baselines3: a VecEnv wrapper and a callback around one multiplier.

``LagrangianVecEnv(venv, multiplier)`` hands the learner r_t − λ·c_t (c_t = ``info["cost"]``;
``info["reward_task"]`` keeps r_t) and sums each arm's cost over its episode; a finished
episode's total goes to ``pending``. ``LagrangianCallback(wrapper)`` updates λ from the
pending episodes at the end of every rollout (PPO: every ``n_steps``; SAC: every
``train_freq``), before the learner's update uses the rewards, and writes ``safety/lambda``,
``safety/episode_cost`` and ``safety/cost_limit`` to TensorBoard. Rewards already in a buffer
keep the λ they were collected with (as in Ray et al.'s implementation: λ is fixed per epoch).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from ..errors import InputError
from .lagrangian import LagrangeMultiplier

__all__ = ["LagrangianVecEnv", "LagrangianCallback"]


class LagrangianVecEnv(VecEnvWrapper):
    """r − λ·cost for the learner; per-episode costs collected for the multiplier."""

    def __init__(self, venv: VecEnv, multiplier: LagrangeMultiplier) -> None:
        super().__init__(venv)
        self.multiplier = multiplier
        self._episode_cost = np.zeros(self.num_envs)
        self.pending: list[float] = []

    def reset(self) -> VecEnvObs:
        self._episode_cost[:] = 0.0
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        obs, reward, done, infos = self.venv.step_wait()
        try:
            cost = np.array([float(info["cost"]) for info in infos])
        except KeyError:
            raise InputError("LagrangianVecEnv: the wrapped env puts no 'cost' in its step infos") from None
        self._episode_cost += cost
        for i in np.flatnonzero(done).tolist():
            self.pending.append(float(self._episode_cost[i]))
            self._episode_cost[i] = 0.0
        for info, r in zip(infos, reward.tolist(), strict=True):
            info["reward_task"] = r
        lam = self.multiplier.value
        return obs, (reward - lam * cost).astype(reward.dtype), done, infos

    def take_pending(self) -> list[float]:
        out, self.pending = self.pending, []
        return out


class LagrangianCallback(BaseCallback):
    """Updates the wrapper's λ at each rollout's end and logs it (TensorBoard ``safety/*``)."""

    def __init__(self, wrapper: LagrangianVecEnv, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.wrapper = wrapper

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        costs = self.wrapper.take_pending()
        m = self.wrapper.multiplier
        m.update(costs)
        self.logger.record("safety/lambda", m.value)
        self.logger.record("safety/cost_limit", m.cost_limit)
        if costs:
            self.logger.record("safety/episode_cost", float(np.mean(costs)))

    def state(self) -> dict[str, Any]:
        m = self.wrapper.multiplier
        return {"lambda": m.value, "updates": m.updates, "cost_limit": m.cost_limit}
