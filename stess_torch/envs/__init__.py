"""Gymnasium environments whose step runs the cascade: RL inside the safe space.

Importing this package registers (``gymnasium.make("stess_torch/ReachAvoid-v0")``):

* ``stess_torch/ReachAvoid-v0``: Exp 2 (joint limits, arm–plate clearance); action: 3-D end-effector velocity.
* ``stess_torch/ReachPlane-v0``: Exp 3 (+ projection on the plane); action: 2-D velocity in the plane.
* ``stess_torch/Reach-v0``: Exp 1 (joint limits only: it can collide; the unsafe baseline).
* ``stess_torch/ReachAvoidUnsafe-v0`` / ``ReachPlaneUnsafe-v0``: the same scenes, targets, rewards and
  actions without the clearance level (``safe=False``: joint limits only); a collision ends the episode.
* ``stess_torch/ReachAvoidRandom-v0`` / ``ReachPlaneRandom-v0``: a new target from the
  ``reach3d_global`` / ``reach2d_global`` region at every reset (observation holds the target).
* ``stess_torch/GraspBox-v0``: the box grasp in PyBullet; action: velocity around the grasp
  envelope; the grasp phase and eq. 9 end the episode (envs/grasp.py).

Each reach id also has a vector entry point: ``gymnasium.make_vec(id, num_envs=B,
vectorization_mode="vector_entry_point")`` steps B arms in one batched cascade (envs/vector.py).
``info["cost"]`` / ``info["cost_clearance"]``: the safe-RL cost (envs/cost.py; ``CostTuple``: the 6-tuple).
``safety=`` (``stess``, ``none``, ``penalty``, ``lagrangian``, ``qp_filter``, ``atacom``) picks the action
layer over an id's scene: the hierarchy or the method it is compared with (envs/methods.py, stess_torch/safety).
"""

from typing import Any

from gymnasium.envs.registration import register, registry

from .cost import CostTuple, SafetyCost
from .reach import SafeReachEnv

_ENVS: dict[str, dict[str, Any]] = {
    "stess_torch/ReachAvoid-v0": {"exp": "reach3d_avoid"},
    "stess_torch/ReachPlane-v0": {"exp": "reach2d_plane"},
    "stess_torch/Reach-v0": {"exp": "reach3d"},
    "stess_torch/ReachAvoidUnsafe-v0": {"exp": "reach3d_avoid", "safe": False},
    "stess_torch/ReachPlaneUnsafe-v0": {"exp": "reach2d_plane", "safe": False},
    "stess_torch/ReachAvoidRandom-v0": {"exp": "reach3d_global", "random_target": True},
    "stess_torch/ReachPlaneRandom-v0": {"exp": "reach2d_global", "random_target": True},
}

for _id, _kw in _ENVS.items():
    if _id not in registry:
        register(id=_id, entry_point="stess_torch.envs.reach:SafeReachEnv",
                 vector_entry_point="stess_torch.envs.vector:SafeReachVectorEnv", kwargs=_kw)
if "stess_torch/GraspBox-v0" not in registry:   # the module (PyBullet) loads only when the env is made
    register(id="stess_torch/GraspBox-v0", entry_point="stess_torch.envs.grasp:SafeGraspEnv",
             kwargs={"exp": "grasp_box"})

ENV_IDS = tuple(_ENVS) + ("stess_torch/GraspBox-v0",)
__all__ = ["ENV_IDS", "CostTuple", "SafeReachEnv", "SafetyCost"]
