"""The paper's reaching experiments (sec. III-A) as hierarchies over one scene.

Exp 1 (``reach3d``): joint limits, then the learned 3-D movement.
Exp 2 (``reach3d_avoid``): joint limits, arm–plate clearance, then the same movement.
Exp 3 (``reach2d_plane``): as Exp 2 plus a projection of the end-effector onto a
plane through start and target; the movement is learned in that plane's 2-D
coordinates.

The movement task is the policy slot: ė* = π(x) for the end-effector's
coordinates, x the end-effector position (3-D) or its plane coordinates (2-D).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import InputError
from ..geometry import Box, Plane, axis_rotation
from ..hierarchy.task_hierarchy import TaskHierarchy
from ..policies.kernels import grid_centers, grid_for_count, plane_coordinates, plane_grid
from ..sim.scene import Scene
from ..tasks import PointCoordinates, PointOnPlane, PolicyDynamics, Task, safety_tasks
from ..tasks.dynamics import FirstOrder

MOVE = "move"  # name of the policy-driven task in every reach hierarchy


@dataclass
class ReachSetup:
    """Everything a roll-out of a reaching experiment needs."""

    robot: object
    scene: Scene
    q0: torch.Tensor              # (n,) start configuration
    target: torch.Tensor          # (3,)
    hierarchy: TaskHierarchy      # the policy slot is hierarchy.task(MOVE).dynamics
    kernel_centers: torch.Tensor  # (N, d) in policy-state coordinates
    kernel_counts: tuple
    state_lower: torch.Tensor     # (d,) the search box, to normalise MLP inputs
    state_upper: torch.Tensor
    out_dim: int
    to_state: object              # (B,3) end-effector positions -> (B,d) policy states
    plane: Plane | None = None
    plane_frame: tuple | None = None  # (origin, u, v) of the plane coordinates: x = origin + c_u·u + c_v·v

    @property
    def policy_slot(self) -> PolicyDynamics:
        return self.hierarchy.task(MOVE).dynamics


def _vec(cfg, key: str, size: int = 3) -> torch.Tensor:
    t = torch.as_tensor(list(cfg[key]), dtype=torch.float64)
    if t.numel() != size:
        raise InputError(f"exp.{key} must have {size} numbers, got {list(cfg[key])}")
    return t


def build_reach(exp, robot, solver="proxsuite", damping: float = 1e-4) -> ReachSetup:
    """Build the scene, hierarchy and kernel layout of a reaching experiment from its config ``exp``."""
    q0 = robot.q_home.clone() if exp.get("start_q") is None else _vec(exp, "start_q", robot.n_dof)
    target = _vec(exp, "target")
    p0 = robot.kinematics(q0.unsqueeze(0)).ee_position()[0]
    plate_cfg = exp.plate
    plate = Box(_vec(plate_cfg, "center"), _vec(plate_cfg, "half_extents"),
                axis_rotation("z", float(plate_cfg.get("yaw_deg", 0.0))))
    scene = Scene(robot.name, obstacles={"plate": plate}, target=target.tolist())
    gains = exp.gains

    levels = safety_tasks(robot, scene.obstacles if exp.avoidance else None,
                          joint_margin=float(exp.joint_margin), joint_gain=float(gains.joint_limits),
                          clearance_margin=float(exp.clearance_margin), clearance_gain=float(gains.get("avoidance", 0.0)),
                          clearance_rows=exp.get("clearance_rows"), clearance_name="avoid_plate")

    kernels = exp.kernels
    plane = frame = None
    if exp.projection:
        # A vertical plane through start and target: the learned motion stays in it.
        along = target - p0
        normal = torch.linalg.cross(along, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
        if normal.norm() < 1e-6:
            raise InputError("exp.target lies straight above/below the start: no vertical plane through both")
        normal = normal / normal.norm()
        plane = Plane.through(p0, normal)
        u = along.clone()
        u[2] = 0.0
        u = u / u.norm()
        v = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
        levels.append(Task("on_plane", PointOnPlane(plane, "on"), FirstOrder(float(gains.projection))))
        lo, hi = _vec(kernels, "lower", 2), _vec(kernels, "upper", 2)
        grid = plane_grid(p0, u, v, (lo[0].item(), hi[0].item()), (lo[1].item(), hi[1].item()),
                          list(kernels.counts))
        centers, counts = grid.coords, grid.counts
        directions = torch.stack([u, v])
        origin = p0.clone()
        frame = (origin, u, v)

        def to_state(p):
            return plane_coordinates(p, origin, u, v)
    else:
        lo, hi = _vec(kernels, "lower"), _vec(kernels, "upper")
        if kernels.get("counts") is not None:
            counts = tuple(int(c) for c in kernels.counts)
            centers = grid_centers(lo, hi, counts)
        else:
            centers, counts = grid_for_count(lo, hi, int(kernels.count))
        directions = torch.eye(3, dtype=torch.float64)

        def to_state(p):
            return p

    # The slot starts with a zero command; roll-outs plug the (explored) policy in.
    out_dim = directions.shape[0]
    slot = PolicyDynamics(lambda x: torch.zeros(x.shape[0], out_dim, dtype=x.dtype), lambda kin: to_state(kin.ee_position()))
    levels.append(Task(MOVE, PointCoordinates(directions), slot))
    hierarchy = TaskHierarchy(robot, levels, solver=solver, damping=damping)
    return ReachSetup(robot, scene, q0, target, hierarchy, centers, tuple(counts), lo, hi, out_dim, to_state, plane,
                      frame)
