"""Gymnasium environments inside the safe space: the action is the lowest level's command.

``SafeReachEnv`` wraps a reaching experiment (``conf/exp/*.yaml``): every
``step(action)`` puts ``action`` (ė*, m/s, in the policy's coordinates: 3-D
world velocity for ``ReachAvoid-v0``, 2-D plane velocity for ``ReachPlane-v0``)
into the hierarchy's policy slot, solves the cascade and integrates the
resulting q̇ for one control period. The safety levels above the slot (joint
limits, arm–plate clearance, the projection) hold whatever the action is, so
any RL library explores without collisions.

Observation (float32): [x, c, c − x], x the policy state (end-effector position
or its plane coordinates), c the target in the same coordinates. Reward per
step: the decrease of the target distance (m, potential-based), minus
eq. 8's α1·‖q̇‖₁·dt; +1 and termination when the distance drops below
``converge_tol``; truncation at ``horizon_s``. ``info``: distance,
min_clearance, collided, safety_slack, is_success, and the safe-RL ``cost``
(1.0 on a sphere-model penetration, self-contact or clearance below
``exp.clearance_margin``, else 0.0) with ``cost_clearance`` (the margin's
deficit, m; envs/cost.py). ``gymnasium.make_vec`` gives B arms in one batched
step (envs/vector.py).

``safe=False`` is the unconstrained baseline on the same scene, target, reward
and action space: the arm–plate clearance level is dropped and the plane
projection (Exp 3) moves down into the movement level, so joint limits are
the only constraint above the action. A collision ends the episode with −1
(as it does in the safe envs, where it cannot happen).
``safety=`` picks the action layer over the same scene instead: the hierarchy (``stess``), the
baseline (``none``) or a method it is compared with (``penalty``, ``lagrangian``, ``qp_filter``,
``atacom``; envs/methods.py says how it combines with the ids, stess_torch/safety holds them).
``reset(options={"target": c})`` sets the target (policy coordinates) for
that episode: a fixed held-out set for ``*Random`` envs.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
import torch
from gymnasium import spaces

from ..errors import InputError
from ..experiments.reach import build_reach
from ..hierarchy.task_hierarchy import TaskHierarchy
from ..robot import Kinematics, Robot
from ..runs.config import load_exp
from ..sim import make_sim
from .actions import command_from_action
from .cost import SafetyCost
from .methods import action_layer, layer_info, resolve_safety, unsafe_hierarchy

__all__ = ["SafeReachEnv", "step_outcome", "unsafe_hierarchy"]


class SafeReachEnv(gym.Env):
    """``SafeReachEnv(exp="reach3d_avoid", random_target=False, max_action=0.5, sim="kinematic", dt=0.01)``.

    random_target: draw the target at every reset uniformly from ``exp.targets``
    (e.g. ``exp="reach3d_global"``), otherwise use ``exp.target``.
    exp_overrides: dict merged into the exp config.
    safe: False drops the clearance level (and puts the projection beside the movement): the baseline.
    solver: the cascade's backend, a name or ``{"backend": name, **options}`` (the Hydra ``solver`` group).
    fast: the compiled pieces (C++ extensions, ~1e-12 from the default path, docs/scale.md): the level
    loop in C++ on 2 threads (``solver.compiled=true``, ``num_threads=2``), the C++ chain's FK
    (``robot.kinematics=compiled``; the vector env raises ``robot.max_batch`` to its B), the C++ rows
    (``robot.compiled_rows=true``) and the C++ self-contact check of the cost (the same counts).
    safety, safety_options: the action layer over this scene and its parameters (envs/methods.py):
    "stess" (default when safe), "none" (default when not), "penalty", "lagrangian", "qp_filter", "atacom".
    """

    metadata = {"render_modes": []}  # noqa: RUF012  (Gymnasium's convention)
    action_space: spaces.Box

    def __init__(self, exp: str = "reach3d_avoid", random_target: bool = False, max_action: float = 0.5,
                 sim: str = "kinematic", dt: float = 0.01, robot: str = "yumi_right",
                 solver: str | Mapping[str, Any] = "proxsuite", exp_overrides: dict[str, Any] | None = None,
                 render_mode: str | None = None, safe: bool = True, fast: bool = False,
                 safety: str | None = None, safety_options: dict[str, Any] | None = None) -> None:
        super().__init__()
        if render_mode is not None:
            raise InputError(f"SafeReachEnv has no render modes, got render_mode={render_mode!r}")
        if not max_action > 0:
            raise InputError(f"max_action must be > 0, got {max_action}")
        self.exp = load_exp(exp, exp_overrides)
        self.robot = Robot.load(robot)
        self.fast = bool(fast)
        if self.fast:
            solver = fast_solver(solver)
            self.robot.use_kinematics("compiled", 8, compiled_rows=True)
        self.setup = build_reach(self.exp, self.robot, solver=solver)
        self.safety = resolve_safety(bool(safe), safety)
        self.safe = self.safety == "stess"
        # The layer q̇ comes from; setup.hierarchy stays the one holding the policy slot.
        self.layer, self.penalty_weight = action_layer(self.setup.hierarchy, self.robot, solver, self.safety,
                                                       safety_options)
        self.setup.hierarchy = self.layer if isinstance(self.layer, TaskHierarchy) else self.layer.command
        # The scene keeps the plate either way: the sim measures the clearance the baseline may break.
        self.sim = make_sim(sim, self.robot, self.setup.scene, dt=dt)
        self.dt = float(dt)
        self.horizon = round(float(self.exp.horizon_s) / self.dt)
        self.tol = float(self.exp.converge_tol)
        self.alpha1 = float(self.exp.reward.alpha1)
        self.random_target = bool(random_target)
        d = self.setup.out_dim
        if self.random_target:
            if self.exp.get("targets") is None:
                raise InputError(f"random_target=True needs exp.targets (lower/upper); exp {exp!r} has none")
            self.t_lower = np.asarray(list(self.exp.targets.lower), dtype=np.float64)
            self.t_upper = np.asarray(list(self.exp.targets.upper), dtype=np.float64)
            if self.t_lower.shape != (d,):
                raise InputError(f"exp.targets must have {d} numbers per bound, got {self.t_lower.tolist()}")
        self.action_space = spaces.Box(-max_action, max_action, shape=(d,), dtype=np.float32)
        # Positions in metres relative to the robot base: ±10 m holds any reachable state.
        self.observation_space = spaces.Box(-10.0, 10.0, shape=(3 * d,), dtype=np.float32)
        self._action = torch.zeros(1, d, dtype=torch.float64)
        self.setup.policy_slot.set_policy(lambda x: self._action.expand(x.shape[0], -1))
        self._frame: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
        if self.setup.plane is not None:
            from ..experiments.global_reach import plane_frame
            self._frame = plane_frame(self.setup)
        self.target_state = self.setup.to_state(self.setup.target.unsqueeze(0))[0]
        self.target_world = self.setup.target.clone()
        self._q: torch.Tensor | None = None
        # robot.kinematics(self._q), shared by the observation, the sim and the next step
        self._kin: Kinematics | None = None
        self._t = 0
        self.cost = SafetyCost(self.robot, float(self.exp.get("clearance_margin", 0.01)), compiled=self.fast)

    # ------------------------------------------------------------------ helpers
    def _world(self, c: torch.Tensor) -> torch.Tensor:
        if self._frame is None:
            return c
        o, u, v = self._frame
        return o + c[0] * u + c[1] * v

    def _observe(self, q: torch.Tensor) -> tuple[torch.Tensor, float]:
        """One FK pass at the new q serves the distance, the simulator's clearance and the next step."""
        with torch.inference_mode():
            self._kin = self.robot.kinematics(q)
            ee = self._kin.ee_position()
            x = self.setup.to_state(ee)[0]
        adopt = getattr(self.sim, "adopt_kinematics", None)   # KinematicSim: no FK pass of its own
        if adopt is not None:
            adopt(self._kin)
        return x, float((ee[0] - self.target_world).norm())

    def _obs(self, x: torch.Tensor) -> np.ndarray:
        c = self.target_state
        return torch.cat([x, c, c - x]).numpy().astype(np.float32)

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if options and "target" in options:
            c = np.asarray(options["target"], dtype=np.float64).reshape(-1)
            if c.shape != (self.setup.out_dim,) or not np.isfinite(c).all():
                raise InputError(f"reset: options['target'] must be {self.setup.out_dim} finite numbers, got {c}")
            self.target_state = torch.as_tensor(c, dtype=torch.float64)
            self.target_world = self._world(self.target_state)
        elif self.random_target:
            c = self.np_random.uniform(self.t_lower, self.t_upper)
            self.target_state = torch.as_tensor(c, dtype=torch.float64)
            self.target_world = self._world(self.target_state)
        self._q = self.sim.reset(self.setup.q0.unsqueeze(0).clone())
        self.setup.hierarchy.solver.reset()   # no warm start from the last episode: reset(seed) repeats exactly
        self._t = 0
        x, d = self._observe(self._q)
        self._dist = d
        return self._obs(x), {"distance": d, "target": self.target_world.numpy().copy()}

    def step(self, action: npt.ArrayLike) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._q is None:
            raise RuntimeError("SafeReachEnv.step called before reset")
        self._action = command_from_action(action, self.action_space, "SafeReachEnv")
        step = self.layer.step(self._q, kin=self._kin)
        qdot = step.qdot
        self._q = self.sim.step(qdot)
        self._t += 1
        x, d = self._observe(self._q)
        clearance = self.sim.min_clearance()
        clear = float(clearance[0])
        rewards, successes, collisions = step_outcome(np.array([self._dist]), np.array([d]),
                                                      np.array([float(qdot.abs().sum())]), np.array([clear]),
                                                      self.alpha1, self.dt, self.tol)
        reward, success, collided = float(rewards[0]), bool(successes[0]), bool(collisions[0])
        self._dist = d
        slack = max((float(v.max()) for v in step.violations.values()), default=0.0)
        assert self._kin is not None   # _observe set it
        cost, deficit, _ = self.cost(clearance, self._kin.sphere_centers())
        if self.penalty_weight:
            reward -= self.penalty_weight * float(cost[0])
        info = {"distance": d, "min_clearance": clear, "collided": collided, "safety_slack": slack,
                "is_success": success, "cost": float(cost[0]), "cost_clearance": float(deficit[0])}
        info.update({k: float(v[0]) for k, v in layer_info(step).items()})
        return self._obs(x), reward, success or collided, self._t >= self.horizon, info

    def close(self) -> None:
        self.sim.close()


def fast_solver(solver: str | Mapping[str, Any]) -> dict[str, Any]:
    """``solver`` (a name or a mapping) with the C++ level loop on 2 threads: ``fast=True``'s cascade."""
    spec = {"backend": solver} if isinstance(solver, str) else dict(solver)
    if spec.get("backend", "proxsuite") != "proxsuite":
        raise InputError(f"fast=True: the compiled cascade is the proxsuite backend's, got solver={solver!r}")
    return {"compiled": True, "num_threads": 2, **spec}


def step_outcome(dist: np.ndarray, d: np.ndarray, qdot_l1: np.ndarray, clear: np.ndarray, alpha1: float, dt: float,
                 tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(reward, success, collided) (B,) of a step from the target distance ``dist`` to ``d``
    with ‖q̇‖₁ ``qdot_l1`` and clearance ``clear``: one formula for the single and the vector env."""
    reward = (dist - d) - alpha1 * qdot_l1 * dt
    success = d < tol
    collided = clear < 0
    reward = reward + np.where(success, 1.0, 0.0)
    reward = reward - np.where(collided, 1.0, 0.0)
    return reward, success, collided
