"""The safe-RL cost both reach environments report, and the 6-tuple wrapper.

Per step and arm, ``info["cost"]`` is 1.0 when a safety condition is violated,
else 0.0: an arm sphere penetrates an obstacle (clearance < 0), two arm spheres
that can meet overlap (the sphere model's self-contacts), or the obstacle
clearance is below the configured margin (``exp.clearance_margin``).
``info["cost_clearance"]`` is that margin's deficit, max(0, margin − clearance)
in metres. The unsafe baselines report the same fields, so a method is judged by
return and cumulative cost (the Safety-Gymnasium / OmniSafe convention).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import torch

from ..errors import InputError
from ..robot import Robot
from ..tasks.self_collision import SelfClearance, near_pairs_extension

__all__ = ["SafetyCost", "CostTuple"]

# Finding the sphere pairs that can meet samples 1000 configurations (~1 s): once per robot.
_PAIRS: dict[tuple[Any, ...], SelfClearance | None] = {}


def _self_clearance(robot: Robot) -> SelfClearance | None:
    key = (robot.name, tuple(robot.joint_names), tuple(float(r) for r in robot.sphere_radii),
           tuple(float(q) for q in robot.q_home))
    if key not in _PAIRS:
        try:
            _PAIRS[key] = SelfClearance.for_robot(robot)
        except InputError:   # no sphere pair of this arm can meet: no self-contact to count
            _PAIRS[key] = None
    return _PAIRS[key]


class SafetyCost:
    """``cost, cost_clearance, self_contacts`` (B,) of clearances (B,) and sphere centres (B,S,3)."""

    def __init__(self, robot: Robot, margin: float, self_collision: bool = True, compiled: bool = False) -> None:
        """``compiled``: the self-contacts through the C++ rows extension (``SelfClearance.contacts``): the same
        counts bit for bit, an ``InputError`` here if it is not built."""
        self.margin = float(margin)
        if not np.isfinite(self.margin) or self.margin < 0:
            raise InputError(f"exp.clearance_margin must be a finite number >= 0, got {margin}")
        self._self = _self_clearance(robot) if self_collision else None
        self.compiled = bool(compiled)
        if self.compiled:
            near_pairs_extension("SafetyCost(compiled=True)")   # fail here, not at the first step

    def __call__(self, clearance: torch.Tensor, centers: torch.Tensor
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        clear = clearance.detach().to(torch.float64).cpu().numpy().reshape(-1)
        deficit = np.maximum(self.margin - clear, 0.0)
        if self._self is None:
            hits = np.zeros(clear.shape, dtype=np.int64)
        else:
            with torch.inference_mode():
                hits = self._self.contacts(centers, compiled=self.compiled).cpu().numpy()
        cost = ((clear < self.margin) | (hits > 0)).astype(np.float64)
        return cost, deficit, hits


class CostTuple(gym.Wrapper):
    """``step`` returns (obs, reward, cost, terminated, truncated, info), cost = ``info["cost"]``:
    what Safety-Gymnasium / OmniSafe-style code expects of a single env."""

    # returns the 6-tuple, not gym.Wrapper.step's 5 (hence the override ignore): this wrapper's purpose
    def step(self, action: Any) -> tuple[Any, SupportsFloat, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        obs, reward, terminated, truncated, info = self.env.step(action)
        if "cost" not in info:
            raise InputError(f"CostTuple: the wrapped env {self.env} puts no 'cost' in its step info")
        return obs, reward, float(info["cost"]), terminated, truncated, info
