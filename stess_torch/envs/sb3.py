"""stable-baselines3's ``VecEnv`` on a :class:`~stess_torch.envs.vector.SafeReachVectorEnv`.

``SB3VecEnv(vector_env)`` gives SB3 agents all B arms of one batched env
(``PPO("MlpPolicy", SB3VecEnv(envs))``). SB3 autoresets on the same step: an arm
that ends returns its reset observation at once, with the final one in
``info["terminal_observation"]``, and ``info["TimeLimit.truncated"]`` is True
when the horizon, not a termination, ended it (SB3's ``DummyVecEnv`` layout). The adapter gets that from the vector
env's next-step mode by resetting the ended arms (``options["reset_mask"]``)
right after the step. Needs the ``rl`` extra (``pip install -e ".[rl]"``):
importing this module imports SB3, ``stess_torch.envs`` does not.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from ..errors import InputError
from .vector import SafeReachVectorEnv

__all__ = ["SB3VecEnv"]


def _per_arm(info: dict[str, Any], n: int) -> list[dict[str, Any]]:
    """Gymnasium's vector info (arrays and ``_key`` masks) as SB3's list of one dict per arm."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    for key, value in info.items():
        if key.startswith("_"):
            continue
        mask = info.get("_" + key)
        rows = list(value) if isinstance(value, np.ndarray) and value.ndim > 1 else np.asarray(value).tolist()
        for i in range(n) if mask is None else np.flatnonzero(mask).tolist():
            out[i][key] = rows[i]
    return out


class SB3VecEnv(VecEnv):
    """The arms of ``venv`` (a SafeReachVectorEnv, or a Gymnasium vector wrapper of one) as SB3's
    ``VecEnv`` (``step_async``/``step_wait``, same-step autoreset)."""

    def __init__(self, venv: gym.vector.VectorEnv) -> None:
        if not isinstance(venv.unwrapped, SafeReachVectorEnv):
            raise InputError(f"SB3VecEnv: venv must be a SafeReachVectorEnv (gymnasium.make_vec(..., "
                             f"vectorization_mode='vector_entry_point')), got {type(venv).__name__}")
        self.venv = venv
        self._actions: np.ndarray | None = None
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    def reset(self) -> VecEnvObs:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options: dict[str, Any] = {}
        if any(self._options):
            if not all(set(o) == {"target"} for o in self._options):
                raise InputError(f"SB3VecEnv.reset: set_options takes {{'target': c}} for every arm, "
                                 f"got {self._options!r}")
            options["target"] = np.stack([np.asarray(o["target"], dtype=np.float64) for o in self._options])
        # SafeReachVectorEnv (as SyncVectorEnv) takes one seed per arm; VectorEnv.reset types only int
        obs, info = self.venv.reset(seed=seeds, options=options)  # type: ignore[arg-type]
        self.reset_infos = _per_arm(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("SB3VecEnv.step_wait called without step_async")
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        done = terminated | truncated
        infos = _per_arm(info, self.num_envs)
        for i, cut in enumerate((truncated & ~terminated).tolist()):   # as SB3's DummyVecEnv, every step
            infos[i]["TimeLimit.truncated"] = cut
        if done.any():
            ended = np.flatnonzero(done)
            final = obs[ended].copy()
            obs, reset_info = self.venv.reset(options={"reset_mask": done})
            resets = _per_arm(reset_info, self.num_envs)
            for k, i in enumerate(ended.tolist()):
                infos[i]["terminal_observation"] = final[k]
                self.reset_infos[i] = resets[i]
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.venv.close()

    # -- attributes and methods: the arms share one env object --------------------
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
