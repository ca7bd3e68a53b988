"""What every training step of an RL run did, counted and logged for the collision audit.

``AuditWrapper`` sits on one env, ``VectorAudit`` on a vector env of B arms: both count collisions,
cost steps, episodes and successes over every step (every arm's step), keep the smallest clearance,
and write each step's joint configuration, clearance, collided flag and episode index into
``qlog/steps_XXXXXXXX.npz`` chunks of ``qlog_every`` rows (float32 configurations), which
``scripts/audit_rl.py`` replays in PyBullet. ``stess_torch.cli.train_rl`` puts them on its envs.

Memory stays bounded: a chunk is written once ``qlog_every`` rows are buffered (a vector env's
step adds B rows, so a chunk holds fewer than ``qlog_every + B``). On disk a row is 41 bytes
before compression (7 float32 joints of the YuMi, clearance, flag, episode, arm) and ~29 after:
a 10⁶-step run writes ~29 MB (PPO on ReachAvoid, 256 arms, 20 000-row chunks).
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, SupportsFloat, cast

import gymnasium as gym
import numpy as np

if TYPE_CHECKING:   # annotations only
    from .reach import SafeReachEnv
    from .vector import SafeReachVectorEnv

__all__ = ["AuditWrapper", "VectorAudit"]


class AuditWrapper(gym.Wrapper):
    """Counts and logs what every env step did: collisions, clearance, configuration, success.

    Sits directly on the env (below SB3's Monitor), so no step escapes it, including the
    steps SB3 takes before learning starts. ``qlog_every`` steps go into one npz chunk.
    """

    def __init__(self, env: gym.Env, qlog_dir: Path, qlog_every: int) -> None:
        super().__init__(env)
        self.qlog_dir = Path(qlog_dir)
        self.qlog_dir.mkdir(parents=True, exist_ok=True)
        self.qlog_every = int(qlog_every)
        self.steps = self.episodes = self.collisions = self.collision_episodes = self.successes = 0
        self.min_clearance = float("inf")
        self.first_success_episode: int | None = None
        self.first_success_step: int | None = None
        self.env_time = 0.0
        self.cost_steps = 0   # steps whose info["cost"] was 1 (penetration, self-contact, clearance < margin)
        self._buf: dict[str, list[Any]] = {"q": [], "clearance": [], "collided": [], "episode": []}
        self._chunk_start = 0
        self._collided_this_episode = False

    def reset(self, **kw: Any) -> tuple[Any, dict[str, Any]]:
        self._collided_this_episode = False
        return self.env.reset(**kw)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        t0 = time.perf_counter()
        obs, reward, term, trunc, info = self.env.step(action)
        self.env_time += time.perf_counter() - t0
        self.steps += 1
        clear, hit = float(info["min_clearance"]), bool(info["collided"])
        self.min_clearance = min(self.min_clearance, clear)
        self.collisions += hit
        self.cost_steps += int(info["cost"] > 0)
        self._collided_this_episode |= hit
        b = self._buf
        q = cast("SafeReachEnv", self.env.unwrapped)._q   # stepped above: not None
        assert q is not None
        b["q"].append(q[0].numpy().astype(np.float32))
        b["clearance"].append(clear)
        b["collided"].append(hit)
        b["episode"].append(self.episodes)
        if term or trunc:
            self.episodes += 1
            self.collision_episodes += self._collided_this_episode
            if info.get("is_success"):
                self.successes += 1
                if self.first_success_episode is None:
                    self.first_success_episode, self.first_success_step = self.episodes, self.steps
        if len(b["q"]) >= self.qlog_every:
            self.flush()
        return obs, reward, term, trunc, info

    def flush(self) -> None:
        """Write the buffered steps as qlog/steps_<first step>.npz (whole, then renamed)."""
        b = self._buf
        if not b["q"]:
            return
        name = self.qlog_dir / f"steps_{self._chunk_start:08d}.npz"
        tmp = name.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, q=np.stack(b["q"]), clearance=np.asarray(b["clearance"], np.float32),
                            collided=np.asarray(b["collided"], bool), episode=np.asarray(b["episode"], np.int32),
                            first_step=np.int64(self._chunk_start))
        os.replace(tmp, name)
        self._chunk_start += len(b["q"])
        for v in b.values():
            v.clear()


class VectorAudit(gym.vector.VectorWrapper):
    """``AuditWrapper``'s counters and qlog for the B arms of a vector env, every arm's step.

    Each stepped arm's configuration (the terminal one too: SB3VecEnv resets ended arms after
    this wrapper's step) goes into the qlog with its arm and a global episode index.
    """

    def __init__(self, env: gym.vector.VectorEnv, qlog_dir: Path, qlog_every: int) -> None:
        super().__init__(env)
        self.qlog_dir = Path(qlog_dir)
        self.qlog_dir.mkdir(parents=True, exist_ok=True)
        self.qlog_every = int(qlog_every)
        self.steps = self.episodes = self.collisions = self.collision_episodes = self.successes = 0
        self.cost_steps = 0
        self.min_clearance = float("inf")
        self.first_success_episode: int | None = None
        self.first_success_step: int | None = None
        self.env_time = 0.0
        B = env.num_envs
        self._episode = np.arange(B)   # each arm's current episode, numbered over all arms
        self._next_episode = B
        self._hit = np.zeros(B, dtype=bool)
        self._buf: dict[str, list[np.ndarray]] = {"q": [], "clearance": [], "collided": [], "episode": [], "arm": []}
        self._buffered = 0
        self._chunk_start = 0

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        t0 = time.perf_counter()
        obs, reward, term, trunc, info = self.env.step(actions)
        self.env_time += time.perf_counter() - t0
        stepped = info.get("_min_clearance")
        if stepped is None:   # every arm reset at this step (next-step autoreset): no arm-step to log
            return obs, reward, term, trunc, info
        arms = np.flatnonzero(stepped)
        clear, hit = info["min_clearance"][arms], info["collided"][arms]
        self.steps += len(arms)
        if len(arms):
            self.min_clearance = min(self.min_clearance, float(clear.min()))
        self.collisions += int(hit.sum())
        self.cost_steps += int((info["cost"][arms] > 0).sum())
        self._hit[arms] |= hit
        q = cast("SafeReachVectorEnv", self.env.unwrapped)._q   # (B,n) after the step, before ended arms reset
        assert q is not None
        b = self._buf
        b["q"].append(q[arms].numpy().astype(np.float32))
        b["clearance"].append(clear.astype(np.float32))
        b["collided"].append(hit)
        b["episode"].append(self._episode[arms].astype(np.int32))
        b["arm"].append(arms.astype(np.int32))
        self._buffered += len(arms)
        for i in np.flatnonzero(term | trunc).tolist():
            self.episodes += 1
            self.collision_episodes += bool(self._hit[i])
            self._hit[i] = False
            if info["is_success"][i]:
                self.successes += 1
                if self.first_success_episode is None:
                    self.first_success_episode, self.first_success_step = self.episodes, self.steps
            self._episode[i] = self._next_episode
            self._next_episode += 1
        if self._buffered >= self.qlog_every:
            self.flush()
        return obs, reward, term, trunc, info

    def flush(self) -> None:
        """Write the buffered arm-steps as qlog/steps_<first arm-step>.npz (whole, then renamed)."""
        b = self._buf
        if not self._buffered:
            return
        name = self.qlog_dir / f"steps_{self._chunk_start:08d}.npz"
        tmp = name.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, q=np.concatenate(b["q"]), clearance=np.concatenate(b["clearance"]),
                            collided=np.concatenate(b["collided"]), episode=np.concatenate(b["episode"]),
                            arm=np.concatenate(b["arm"]), first_step=np.int64(self._chunk_start))
        os.replace(tmp, name)
        self._chunk_start += self._buffered
        self._buffered = 0
        for v in b.values():
            v.clear()
