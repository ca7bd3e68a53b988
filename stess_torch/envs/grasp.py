"""``GraspBox-v0``: the paper's box grasp (sec. III-B) as a Gymnasium environment, in PyBullet.

The action is the lowest level's command: the gripper's velocity around the
grasp-envelope cylinder (1-D, m/s). The levels above it (joint limits,
arm–table clearance, the envelope: vertical axis, approach axis at the
cylinder axis, on the cylinder, on the plane) hold whatever the action is.
After ``horizon_s`` the experiment's grasp phase (close in, close the fingers,
lift) runs and the episode ends with eq. 9's reward exp(−η1·d − η2·I_failed);
every earlier step gives 0. Observation: [x, t/T], x the gripper's (x, y).
``info``: distance to the principal axis, min_clearance (the episode's so far), is_success (at the
end), and the safe-RL ``cost`` / ``cost_clearance`` of the reach envs (envs/cost.py): PyBullet's
arm–table clearance of this step against ``exp.clearance_margin``, the sphere model's self-contacts;
the last step's counts the grasp phase's closest approach too.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
import torch
from gymnasium import spaces

from ..errors import InputError
from ..experiments.grasp import build_grasp
from ..experiments.grasping import GraspPhase
from ..experiments.reward import grasp_reward
from ..robot import Kinematics, Robot
from ..runs.config import load_exp
from ..sim import make_sim
from .actions import command_from_action
from .cost import SafetyCost


class SafeGraspEnv(gym.Env):
    """``SafeGraspEnv(exp="grasp_box", max_action=0.2, dt=0.01)``."""

    metadata = {"render_modes": []}  # noqa: RUF012  (Gymnasium's convention)
    action_space: spaces.Box

    def __init__(self, exp: str = "grasp_box", max_action: float = 0.2, dt: float = 0.01, robot: str = "yumi_right",
                 exp_overrides: dict[str, Any] | None = None, render_mode: str | None = None) -> None:
        super().__init__()
        if render_mode is not None:
            raise InputError(f"SafeGraspEnv has no render modes, got render_mode={render_mode!r}")
        self.exp = load_exp(exp, exp_overrides)
        solver = self.exp.get("solver_backend") or "proxsuite"
        self.robot = Robot.load(robot)
        self.setup = build_grasp(self.exp, self.robot, solver=solver)
        self.sim = make_sim("bullet", self.robot, self.setup.scene, dt=dt)
        self.grasp = GraspPhase(self.setup, self.exp.grasp, dt, solver=solver)
        self.horizon = round(float(self.exp.horizon_s) / float(dt))
        d, D = self.setup.kernel_centers.shape[1], self.setup.out_dim
        self.action_space = spaces.Box(-max_action, max_action, shape=(D,), dtype=np.float32)
        self.observation_space = spaces.Box(-10.0, 10.0, shape=(d + 1,), dtype=np.float32)
        self._action = torch.zeros(1, D, dtype=torch.float64)
        self.setup.policy_slot.set_policy(lambda x: self._action.expand(x.shape[0], -1))
        self._q: torch.Tensor | None = None
        self._kin: Kinematics | None = None   # robot.kinematics(self._q), from the last observation
        self.cost = SafetyCost(self.robot, float(self.exp.get("clearance_margin", 0.01)))

    def _obs(self, q: torch.Tensor) -> np.ndarray:
        """The observation at q; its FK pass (``self._kin``) also serves the distance and the next step."""
        with torch.inference_mode():
            self._kin = self.robot.kinematics(q)
            x = self.setup.to_state(self._kin.ee_position())[0]
        return np.concatenate([x.numpy(), [self._t / self.horizon]]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._q = self.sim.reset(self.setup.q0.unsqueeze(0).clone())
        self.setup.hierarchy.solver.reset()
        self._t = 0
        self._clear = float(self.sim.min_clearance()[0])
        return self._obs(self._q), {}

    def step(self, action: npt.ArrayLike) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._q is None:
            raise RuntimeError("SafeGraspEnv.step called before reset")
        self._action = command_from_action(action, self.action_space, "SafeGraspEnv")
        qdot = self.setup.hierarchy.step(self._q, kin=self._kin).qdot
        self._q = self.sim.step(qdot)
        self._t += 1
        clearance = self.sim.min_clearance()
        self._clear = min(self._clear, float(clearance[0]))
        obs = self._obs(self._q)
        assert self._kin is not None   # _obs just computed it
        with torch.inference_mode():
            d = float(self.setup.principal.distance(self._kin.ee_position())[0])
        info = {"distance": d, "min_clearance": self._clear, "is_success": False}
        if self._t < self.horizon:
            cost, deficit, _ = self.cost(clearance, self._kin.sphere_centers())
            info.update(cost=float(cost[0]), cost_clearance=float(deficit[0]))
            return obs, 0.0, False, False, info
        out = self.grasp.run(self.sim, self._q)
        self._clear = min(self._clear, float(out.min_clearance[0]))
        cost, deficit, _ = self.cost(torch.minimum(clearance, torch.as_tensor(out.min_clearance).to(clearance)),
                                     self._kin.sphere_centers())
        info.update(cost=float(cost[0]), cost_clearance=float(deficit[0]))
        ok = bool(out.success[0])
        rw = self.exp.reward
        r = float(grasp_reward(torch.tensor([d]), torch.tensor([not ok]), float(rw.eta1), float(rw.eta2))[0])
        info.update(min_clearance=self._clear, is_success=ok, rise=float(out.rise[0]))
        return obs, r, True, False, info   # the grasp phase moved the sim, not self._q

    def close(self) -> None:
        self.sim.close()
