"""B reach arms in one Gymnasium vector environment: one batched cascade and integration per step.

``gymnasium.make_vec("stess_torch/ReachAvoid-v0", num_envs=B, vectorization_mode="vector_entry_point")``
(any reach id of envs/__init__.py) returns a :class:`SafeReachVectorEnv`. Every
``step`` solves the hierarchy for all B arms in one call (the cascade is batched,
each arm with its own warm starts) and integrates q̇ for all of them at once in
the kinematic simulator; PyBullet stays single-env (``sim="bullet"`` is an error).

Each arm behaves as the single env (envs/reach.py) does with the same seed and
actions: the same observation, reward, termination, truncation and info, up to
the last bit of batched against single-row arithmetic.

Autoreset: **next-step** (``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP``,
Gymnasium's default, as ``SyncVectorEnv`` does it). The step on which an arm
terminates or truncates returns its final observation; the arm's next ``step``
ignores its action, resets it, and returns its reset observation with reward 0,
terminated and truncated False, and the reset info (``distance``, ``target``).

Seeding as ``SyncVectorEnv``: ``reset(seed=s)`` seeds arm i with s + i (a list
gives one seed per arm); each arm keeps its own generator, so the ``*Random``
envs draw a target per arm at each of its resets. ``reset(options=...)`` takes
the single env's ``{"target": c}`` (c: D numbers for every arm, or (B, D)) and
Gymnasium's ``{"reset_mask": (B,) bool}`` (reset only those arms).

``info`` holds arrays (B,) with Gymnasium's ``_key`` masks: the single env's
distance, min_clearance, collided, safety_slack, is_success, and the safe-RL
``cost`` and ``cost_clearance`` (envs/cost.py).
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np
import numpy.typing as npt
import torch
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..errors import InputError
from ..robot import Kinematics
from ..sim.kinematic import KinematicSim
from .methods import layer_info
from .reach import SafeReachEnv, step_outcome

__all__ = ["SafeReachVectorEnv", "check_num_envs"]


def check_num_envs(num_envs: Any) -> int:
    """``num_envs`` as an int >= 1; an InputError naming it for anything else (0, -1, "abc", 2.5, True)."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, numbers.Integral) or int(num_envs) < 1:
        raise InputError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    return int(num_envs)


class SafeReachVectorEnv(VectorEnv):
    """``SafeReachVectorEnv(num_envs, exp="reach3d_avoid", ...)``: B arms of ``SafeReachEnv(exp, ...)``.

    Takes the single env's keywords; ``sim`` must be ``"kinematic"``. ``fast=True``: the single env's
    compiled pieces, the C++ chain taking all B arms (``robot.max_batch = B``).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}  # noqa: RUF012  (Gymnasium's)
    single_action_space: spaces.Box
    single_observation_space: spaces.Box

    def __init__(self, num_envs: int, exp: str = "reach3d_avoid", random_target: bool = False,
                 max_action: float = 0.5, sim: str = "kinematic", dt: float = 0.01, robot: str = "yumi_right",
                 solver: str | Mapping[str, Any] = "proxsuite", exp_overrides: dict[str, Any] | None = None,
                 render_mode: str | None = None, safe: bool = True, fast: bool = False,
                 safety: str | None = None, safety_options: dict[str, Any] | None = None) -> None:
        B = check_num_envs(num_envs)
        if sim != "kinematic":
            raise InputError(f"SafeReachVectorEnv: sim must be 'kinematic' (PyBullet runs one arm per env: "
                             f"use gymnasium.make), got sim={sim!r}")
        # One arm's setup (scene, hierarchy, targets, spaces); its simulator takes B rows.
        self.env = SafeReachEnv(exp=exp, random_target=random_target, max_action=max_action, sim=sim, dt=dt,
                                robot=robot, solver=solver, exp_overrides=exp_overrides, render_mode=render_mode,
                                safe=safe, fast=fast, safety=safety, safety_options=safety_options)
        e = self.env
        if e.fast:   # the C++ chain for the whole batch: one call for B arms' frames
            e.robot.use_kinematics("compiled", max(B, 8), compiled_rows=True)
        self.num_envs = B
        self.render_mode = None
        self.setup, self.robot, self.cost = e.setup, e.robot, e.cost
        assert isinstance(e.sim, KinematicSim)   # sim="kinematic", checked above
        self.sim = e.sim
        self.single_action_space = e.action_space
        self.single_observation_space = cast(spaces.Box, e.observation_space)
        self.action_space = cast(spaces.Box, batch_space(e.action_space, B))
        self.observation_space = batch_space(e.observation_space, B)
        self.dt, self.horizon, self.tol, self.alpha1 = e.dt, e.horizon, e.tol, e.alpha1
        d = self.setup.out_dim
        self._actions = torch.zeros(B, d, dtype=torch.float64)
        self.setup.policy_slot.set_policy(lambda x: self._actions)
        self.target_state = e.target_state.expand(B, d).clone()   # (B,D) policy coordinates
        self.target_world = e.target_world.expand(B, 3).clone()   # (B,3)
        self._rngs: list[np.random.Generator | None] = [None] * B
        self._q: torch.Tensor | None = None
        self._kin: Kinematics | None = None   # FK at self._q: the observation, the sim and the next step
        self._t = np.zeros(B, dtype=np.int64)
        self._dist = np.zeros(B)
        self._obs = np.zeros((B, 3 * d), dtype=np.float32)
        self._autoreset = np.zeros(B, dtype=bool)

    # ------------------------------------------------------------------ helpers
    def _world(self, c: torch.Tensor) -> torch.Tensor:
        """(k,3) world points of targets c (k,D) in policy coordinates (the single env's ``_world`` per row)."""
        frame = self.env._frame
        if frame is None:
            return c.clone()
        o, u, v = frame
        return o + c[:, :1] * u + c[:, 1:2] * v

    def _observe(self, q: torch.Tensor) -> np.ndarray:
        """Observations (B,3D) and distances (B,) at q (B,n): one FK pass for all arms."""
        with torch.inference_mode():
            self._kin = self.robot.kinematics(q)
            ee = self._kin.ee_position()
            x = self.setup.to_state(ee)
        self.sim.adopt_kinematics(self._kin)
        c = self.target_state
        self._obs = torch.cat([x, c, c - x], dim=1).numpy().astype(np.float32)
        return (ee - self.target_world).norm(dim=1).numpy()

    def _targets(self, target: Any, idx: np.ndarray) -> torch.Tensor:
        d = self.setup.out_dim
        c = np.asarray(target, dtype=np.float64)
        if c.shape == (d,):
            c = np.broadcast_to(c, (len(idx), d))
        elif c.shape == (self.num_envs, d):
            c = c[idx]
        else:
            raise InputError(f"reset: options['target'] must be {d} numbers or ({self.num_envs}, {d}), "
                             f"got shape {c.shape}")
        if not np.isfinite(c).all():
            raise InputError(f"reset: options['target'] must be finite, got {target!r}")
        return torch.as_tensor(np.array(c), dtype=torch.float64)

    def _reset_arms(self, idx: np.ndarray, seeds: Sequence[int | None], target: Any = None) -> None:
        """Seeds, targets, q0, clock and cold solver starts of arms ``idx``; the caller re-observes."""
        for i in idx.tolist():
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(seeds[i])
        if target is not None:
            c = self._targets(target, idx)
        elif self.env.random_target:
            c = torch.as_tensor(np.stack([self._rngs[i].uniform(self.env.t_lower, self.env.t_upper)
                                          for i in idx.tolist()]), dtype=torch.float64)
        else:
            c = None
        if c is not None:
            self.target_state[idx] = c
            self.target_world[idx] = self._world(c)
        q0 = self.setup.q0.unsqueeze(0)
        if self._q is None or len(idx) == self.num_envs:
            q = q0.expand(self.num_envs, -1).clone()
        else:
            q = self._q.clone()
            q[torch.from_numpy(idx)] = q0
        self._q = self.sim.reset(q)
        self._t[idx] = 0
        self._autoreset[idx] = False
        self.setup.hierarchy.solver.forget(idx.tolist())   # as the single env's reset: no warm start

    def _reset_info(self, mask: np.ndarray, dist: np.ndarray) -> dict[str, Any]:
        return {"distance": np.where(mask, dist, 0.0), "_distance": mask.copy(),
                "target": np.where(mask[:, None], self.target_world.numpy(), 0.0), "_target": mask.copy()}

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        B = self.num_envs
        super().reset(seed=seed if isinstance(seed, int) else None)
        if seed is None:
            seeds: list[int | None] = [None] * B
        elif isinstance(seed, numbers.Integral) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(B)]
        elif isinstance(seed, Sequence) and len(seed) == B:
            seeds = list(seed)
        else:
            raise InputError(f"reset: seed must be None, an int or {B} seeds (one per arm), got {seed!r}")
        options = dict(options or {})
        mask = np.ones(B, dtype=bool)
        if "reset_mask" in options:
            mask = np.asarray(options.pop("reset_mask"))
            if mask.dtype != np.bool_ or mask.shape != (B,):
                raise InputError(f"reset: options['reset_mask'] must be a ({B},) bool array, got {mask!r}")
            if self._q is None and not mask.all():
                raise InputError("reset: options['reset_mask'] needs a first reset of every arm")
        self._reset_arms(np.flatnonzero(mask), seeds, options.get("target"))
        dist = self._observe(self._q)   # type: ignore[arg-type]  # not None: _reset_arms set it
        self._dist = np.where(mask, dist, self._dist)
        return self._obs.copy(), self._reset_info(mask, dist)

    def step(self, actions: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self._q is None:
            raise RuntimeError("SafeReachVectorEnv.step called before reset")
        space = self.single_action_space
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != self.action_space.shape or not np.isfinite(a).all():
            raise InputError(f"SafeReachVectorEnv: actions must be {self.action_space.shape} finite numbers, "
                             f"got shape {a.shape}")
        # Clipped to the command limit, as the single env does (envs/actions.py).
        self._actions = torch.from_numpy(np.clip(a, space.low, space.high))
        auto = self._autoreset.copy()
        step = self.env.layer.step(self._q, kin=self._kin)
        qdot = step.qdot
        if auto.any():   # these arms reset instead of stepping: their q̇ is dropped
            qdot = qdot.masked_fill(torch.from_numpy(auto).unsqueeze(1), 0.0)
        self._q = self.sim.step(qdot)
        if auto.any():
            self._reset_arms(np.flatnonzero(auto), [None] * self.num_envs)
        self._t[~auto] += 1
        d = self._observe(self._q)
        clearance = self.sim.min_clearance()
        clear = clearance.numpy()
        reward, success, collided = step_outcome(self._dist, d, qdot.abs().sum(dim=1).numpy(), clear,
                                                 self.alpha1, self.dt, self.tol)
        violations = list(step.violations.values())
        slack = torch.stack(violations).max(dim=0).values.numpy() if violations else np.zeros(self.num_envs)
        assert self._kin is not None   # _observe set it
        cost, deficit, _ = self.cost(clearance, self._kin.sphere_centers())
        if self.env.penalty_weight:
            reward = reward - self.env.penalty_weight * cost
        self._dist = d
        stepped = ~auto
        terminated = (success | collided) & stepped
        truncated = (self._t >= self.horizon) & stepped
        self._autoreset = terminated | truncated
        # SyncVectorEnv's layout: each key with its mask, present when some arm reports it.
        info = self._reset_info(auto, d) if auto.any() else {}
        info["distance"], info["_distance"] = d, np.ones(self.num_envs, dtype=bool)
        if stepped.any():
            every = not auto.any()   # the usual step: no arm resets, nothing to mask out
            for key, value in (("min_clearance", clear), ("collided", collided), ("safety_slack", slack),
                               ("is_success", success), ("cost", cost), ("cost_clearance", deficit),
                               *layer_info(step).items()):
                info[key] = value if every else np.where(stepped, value, np.zeros((), dtype=value.dtype))
                info["_" + key] = stepped.copy()
        return self._obs.copy(), np.where(stepped, reward, 0.0), terminated, truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        self.env.close()
