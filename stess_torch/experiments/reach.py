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

import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import torch
from omegaconf import DictConfig

from ..errors import ConfigError
from ..geometry import Box, Plane, axis_rotation
from ..hierarchy.task_hierarchy import TaskHierarchy
from ..policies.kernels import EndEffectorState, grid_centers, grid_for_count, plane_coordinates, plane_grid
from ..sim.scene import Scene
from ..tasks import PointCoordinates, PointOnPlane, PolicyDynamics, Task, safety_tasks
from ..tasks.dynamics import FirstOrder
from .reward import reach_rewards, returns
from .rollout import RolloutBatch, slot_dynamics
from .specs import BoxSpec, ReachSpec
from .start import choose_start, reference_arm

if TYPE_CHECKING:   # annotations only: the reference arm is loaded lazily (place_for_robot)
    from ..robot import Robot

MOVE = "move"  # name of the policy-driven task in every reach hierarchy


@dataclass
class ReachSetup:
    """Everything a roll-out of a reaching experiment needs."""

    robot: Robot
    scene: Scene
    q0: torch.Tensor              # (n,) start configuration
    target: torch.Tensor          # (3,)
    hierarchy: TaskHierarchy      # the policy slot is hierarchy.task(MOVE).dynamics
    kernel_centers: torch.Tensor  # (N, d) in policy-state coordinates
    kernel_counts: tuple[int, ...]
    state_lower: torch.Tensor     # (d,) the search box, to normalise MLP inputs
    state_upper: torch.Tensor
    out_dim: int
    to_state: Callable[[torch.Tensor], torch.Tensor]   # (B,3) end-effector positions -> (B,d) policy states
    plane: Plane | None = None
    # (origin, u, v) of the plane coordinates: x = origin + c_u·u + c_v·v
    plane_frame: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None

    @property
    def policy_slot(self) -> PolicyDynamics:
        return slot_dynamics(self.hierarchy, MOVE)


def _tensor(values: Sequence[float], key: str, size: int) -> torch.Tensor:
    t = torch.tensor(values, dtype=torch.float64)
    if t.numel() != size:
        raise ConfigError(f"exp.{key} must have {size} numbers, got {list(values)}")
    return t


def build_reach(spec: ReachSpec | Mapping[str, Any], robot: Robot, solver: str | Mapping[str, Any] = "proxsuite",
                damping: float = 1e-4) -> ReachSetup:
    """The scene, hierarchy and kernel layout of a reaching experiment.

    spec: a :class:`ReachSpec` (or a config mapping, read by ``ReachSpec.from_config``).
    solver, damping: the cascade's backend (a name or ``{"backend": name, **options}``) and λ.
    """
    if not isinstance(spec, ReachSpec):
        spec = ReachSpec.from_config(spec)
    # An arm without a q_home of its own (robot=urdf) gets a start chosen for this experiment (start.py);
    # every other arm starts at its q_home, as before.
    chosen = spec.start_q is None and not getattr(robot, "home_given", True)
    start = choose_start(spec, robot, place_for_robot) if chosen else None
    spec = place_for_robot(spec, robot, start)
    if start is not None:
        q0 = start
    else:
        q0 = robot.q_home.clone() if spec.start_q is None else _tensor(spec.start_q, "start_q", robot.n_dof)
    target = _tensor(spec.target, "target", 3)
    p0 = robot.kinematics(q0.unsqueeze(0)).ee_position()[0]
    check_reachable(robot, target, "exp.target")
    pc = spec.plate
    plate = Box(torch.tensor(pc.center, dtype=torch.float64), torch.tensor(pc.half_extents, dtype=torch.float64),
                axis_rotation("z", pc.yaw_deg))
    scene = Scene(robot.name, obstacles={"plate": plate}, target=target)
    gains = spec.gains

    levels = safety_tasks(robot, scene.obstacles if spec.avoidance else None,
                          joint_margin=spec.joint_margin, joint_gain=gains.joint_limits,
                          clearance_margin=spec.clearance_margin, clearance_gain=gains.avoidance,
                          clearance_rows=spec.clearance_rows, clearance_name="avoid_plate",
                          self_collision=spec.self_collision)

    kernels = spec.kernels
    plane: Plane | None = None
    frame: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
    counts: tuple[int, ...]
    if spec.projection:
        # A vertical plane through start and target: the learned motion stays in it.
        along = target - p0
        normal = torch.linalg.cross(along, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))
        if normal.norm() < 1e-6:
            raise ConfigError("exp.target lies straight above/below the start: no vertical plane through both")
        normal = normal / normal.norm()
        plane = Plane.through(p0, normal)
        u = along.clone()
        u[2] = 0.0
        u = u / u.norm()
        v = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
        levels.append(Task("on_plane", PointOnPlane(plane, "on"), FirstOrder(gains.projection)))
        lo, hi = _tensor(kernels.lower, "kernels.lower", 2), _tensor(kernels.upper, "kernels.upper", 2)
        if kernels.counts is None:
            raise ConfigError("exp.kernels.counts [n_u, n_v] is needed for a plane grid (exp.projection)")
        grid = plane_grid(p0, u, v, (lo[0].item(), hi[0].item()), (lo[1].item(), hi[1].item()),
                          list(kernels.counts))
        centers, counts = grid.coords, grid.counts
        directions = torch.stack([u, v])
        origin = p0.clone()
        frame = (origin, u, v)

        def to_state(p: torch.Tensor) -> torch.Tensor:
            return plane_coordinates(p, origin, u, v)
    else:
        lo, hi = _tensor(kernels.lower, "kernels.lower", 3), _tensor(kernels.upper, "kernels.upper", 3)
        warn_unreachable_box(robot, lo, hi, "exp.kernels")
        if kernels.counts is not None:
            counts = tuple(kernels.counts)
            centers = grid_centers(lo, hi, counts)
        elif kernels.count is not None:
            centers, counts = grid_for_count(lo, hi, int(kernels.count))
        else:
            raise ConfigError("exp.kernels needs counts (per axis) or count")
        directions = torch.eye(3, dtype=torch.float64)

        def to_state(p: torch.Tensor) -> torch.Tensor:
            return p

    # The slot starts with a zero command; roll-outs plug the (explored) policy in.
    out_dim = directions.shape[0]
    slot = PolicyDynamics(lambda x: torch.zeros(x.shape[0], out_dim, dtype=x.dtype), EndEffectorState(frame))
    levels.append(Task(MOVE, PointCoordinates(directions), slot))
    hierarchy = TaskHierarchy(robot, levels, solver=solver, damping=damping)
    return ReachSetup(robot, scene, q0, target, hierarchy, centers, tuple(counts), lo, hi, out_dim, to_state, plane,
                      frame)



def reach_score(setup: ReachSetup, exp: DictConfig, batch: RolloutBatch) -> tuple[torch.Tensor, ...]:
    """(d (B,), Q (B,T), R (B,), success (B,) bool) of a batch of reach roll-outs (eq. 8).

    d is the final end-effector distance to the target, logged as ``final_distance``; success is
    the convergence test of a noise-free roll-out. Differentiable in the batch.
    """
    d = (batch.final_ee - setup.target).norm(dim=1)
    rw = exp.reward
    r = reach_rewards(batch.qdot, d, float(rw.alpha1), float(rw.alpha2))
    Q, R = returns(r, rw.returns)
    return d, Q, R, d < float(exp.converge_tol)

def place_for_robot(spec: ReachSpec, robot: Robot, start: torch.Tensor | None = None) -> ReachSpec:
    """The spec's geometry moved from ``spec.geometry_robot`` (the arm it was written for) onto ``robot``.

    A point p becomes p0' + s·(p − p0): p0, p0' the two arms' end-effector at their
    start (the reference's ``q_home``; ``robot``'s ``start``, else its ``q_home``), s the ratio of their
    reaches (``Robot.reach``).
    Only a shift and a scale: the plate keeps its yaw and the kernel box stays an
    axis-aligned box, so the search grid is the same grid, scaled. The plate's
    thickness is not scaled. For the arm the geometry was written for the spec is
    returned as it is (no float round trip: the YuMi runs are bit-identical).
    """
    ref_name = spec.geometry_robot
    if ref_name is None or ref_name == robot.name:
        return spec
    from ..robot import KNOWN_ROBOTS  # lazily: only a moved experiment loads the reference arm

    if ref_name not in KNOWN_ROBOTS:
        raise ConfigError(f"exp.geometry_robot={ref_name!r} is not a known robot {sorted(KNOWN_ROBOTS)}")
    if spec.start_q is not None:
        raise ConfigError(f"exp.start_q is in {ref_name!r}'s joints; for robot {robot.name!r} set it to null and "
                          "give the robot's own start as robot.q_home=[...] (robot=urdf without one: chosen for "
                          "you), or set exp.geometry_robot=null and give absolute geometry")
    ref = reference_arm(ref_name)
    p_ref = ref.kinematics(ref.q_home.unsqueeze(0)).ee_position()[0]
    q_new = robot.q_home if start is None else start
    p_new = robot.kinematics(q_new.unsqueeze(0)).ee_position()[0]
    s = robot.reach()[1] / ref.reach()[1]

    def move(p: Sequence[float]) -> tuple[float, float, float]:
        x, y, z = (float(c) for c in p_new + s * (torch.as_tensor(p, dtype=torch.float64) - p_ref))
        return x, y, z

    pc, k = spec.plate, spec.kernels
    h = pc.half_extents
    plate = BoxSpec(move(pc.center), (s * h[0], s * h[1], h[2]), pc.yaw_deg)
    if spec.projection:     # plane coordinates relative to the start: only scaled
        kernels = replace(k, lower=tuple(s * x for x in k.lower), upper=tuple(s * x for x in k.upper))
    else:
        kernels = replace(k, lower=move(k.lower), upper=move(k.upper))
    return replace(spec, target=move(spec.target), plate=plate, kernels=kernels, geometry_robot=robot.name)


def check_reachable(robot: Robot, point: torch.Tensor, key: str) -> None:
    """ConfigError when ``point`` lies beyond the arm's reach (``Robot.reach``): no policy could get there."""
    origin, radius = robot.reach()
    d = float((point - origin).norm())
    if d > radius:
        raise ConfigError(f"{key}={[round(float(x), 3) for x in point]} is {d:.2f} m from the arm's base link "
                          f"at {[round(float(x), 3) for x in origin]}, beyond its reach of {radius:.2f} m")


def warn_unreachable_box(robot: Robot, lower: torch.Tensor, upper: torch.Tensor, key: str) -> None:
    """A warning when part of a kernel box lies beyond the arm's reach: those kernels can never be active."""
    origin, radius = robot.reach()
    corners = torch.cartesian_prod(*[torch.stack([lo, hi]) for lo, hi in zip(lower, upper, strict=True)])
    far = (corners - origin).norm(dim=1).max()
    if far > radius:
        warnings.warn(f"{key}: a corner of the box [{lower.tolist()}, {upper.tolist()}] is {float(far):.2f} m from "
                      f"the arm's base link, beyond its reach of {radius:.2f} m; kernels there stay unused",
                      stacklevel=3)
