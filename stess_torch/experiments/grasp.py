"""The paper's grasping experiment (sec. III-B, Fig. 6) in PyBullet: grasp envelopes + a learned approach.

Hierarchy, highest priority first:

1. joint limits;
2. arm–table clearance (every collision sphere a margin above the table);
3. the grasp envelope (ė* = −λe): the gripper's vertical axis along the
   cylinder axis z0, its approach axis pointing at z0, the end-effector point
   on the outer cylinder, and between an upper and a lower plane (toy) or on a
   single plane (box);
4. the policy slot: ė* = π(x) in the tangent space those leave free, through
   ``CylinderTangentCoordinates``: around the cylinder and along it (toy, 2-D),
   around it only (box, 1-D). x is the end-effector position (x, y, z) for the
   toy and (x, y) for the box, the paper's states.

After every roll-out ``GraspPhase`` closes in onto the inner cylinder, closes
the fingers and lifts; the reward is eq. 9 with d the distance from the
roll-out's final gripper point to the object's principal axis line v.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import torch
from omegaconf import DictConfig

from ..errors import ConfigError, InputError
from ..geometry import Box, Cylinder, Line, Plane, Sphere
from ..hierarchy.task_hierarchy import TaskHierarchy
from ..policies.kernels import cylinder_grid
from ..runs.runner import TrialRunner
from ..sim.scene import Scene, SceneObject, yaw_quaternion
from ..tasks import (
    AxisAlignment,
    AxisAlongDirection,
    AxisPointsAtLine,
    AxisRadialToLine,
    CylinderTangentCoordinates,
    FirstOrder,
    PointBetweenPlanes,
    PointOnCylinder,
    PointOnPlane,
    PolicyDynamics,
    Task,
    safety_tasks,
)
from .grasping import GraspOutcome, GraspPhase
from .reward import grasp_reward
from .rollout import RolloutBatch, slot_dynamics
from .specs import EnvelopeSpec, GraspGains, GraspSpec, ObjectSpec

if TYPE_CHECKING:
    from ..robot import Robot

MOVE = "move"  # the policy-driven task, as in the reach hierarchies
UP = (0.0, 0.0, 1.0)
_UP = torch.tensor(UP, dtype=torch.float64)   # as the geometry primitives hold their vectors
SAFETY_LEVELS = (0, 1)  # joint limits, arm–table clearance: the levels whose slack is checked


def build_object(spec: ObjectSpec | Mapping[str, Any]) -> SceneObject:
    """The object to grasp (``exp.object``): parts (box/sphere in the object frame), pose, mass, friction."""
    if not isinstance(spec, ObjectSpec):
        spec = ObjectSpec.from_config(spec)
    parts: dict[str, Box | Sphere] = {}
    for name, p in spec.parts.items():
        center = torch.tensor(p.center, dtype=torch.float64)
        if p.type == "box":
            if p.half_extents is None:
                raise ConfigError(f"exp.object.parts.{name}: a box needs half_extents")
            parts[name] = Box(center, torch.tensor(p.half_extents, dtype=torch.float64))
        else:
            if p.radius is None:
                raise ConfigError(f"exp.object.parts.{name}: a sphere needs a radius")
            parts[name] = Sphere(center, float(p.radius))
    return SceneObject(parts, tuple(float(x) for x in spec.position), yaw_quaternion(spec.yaw_deg), spec.mass,
                       spec.friction, tuple(spec.no_contact_links), tuple(spec.rgba))


@dataclass
class GraspSetup:
    """Everything a grasp roll-out needs (the fields ``rollout`` and the runner read, as ``ReachSetup``)."""

    robot: Robot
    scene: Scene
    q0: torch.Tensor              # (n,)
    target: torch.Tensor          # (3,) a point of the principal axis v (for logs)
    # the policy slot is hierarchy.task(MOVE).dynamics; set by build_grasp once the setup gives its levels
    hierarchy: TaskHierarchy = field(init=False)
    kernel_centers: torch.Tensor  # (N, d) in policy-state coordinates
    kernel_counts: tuple[int, ...]
    state_lower: torch.Tensor
    state_upper: torch.Tensor
    out_dim: int
    to_state: Callable[[torch.Tensor], torch.Tensor]   # (B,3) end-effector positions -> (B,d) policy states
    object_name: str
    principal: Line               # v: the reward's d is the distance to this line
    outer: Cylinder
    inner: Cylinder
    axial: bool                   # 2-D search (toy) or 1-D (box)
    ref_dir: tuple[float, float, float]
    table: Box
    envelope: EnvelopeSpec
    gains: GraspGains
    joint_margin: float
    clearance_margin: float
    clearance_rows: int | None

    @property
    def policy_slot(self) -> PolicyDynamics:
        return slot_dynamics(self.hierarchy, MOVE)

    def safety_tasks(self) -> list[Task]:
        """Joint limits, then arm–table clearance: the levels above the envelope."""
        g = self.gains
        return safety_tasks(self.robot, {"table": self.table}, joint_margin=self.joint_margin,
                            joint_gain=float(g.joint_limits), clearance_margin=self.clearance_margin,
                            clearance_gain=float(g.avoidance), clearance_rows=self.clearance_rows,
                            clearance_name="table_clearance")

    def envelope_tasks(self, cylinder: Cylinder, planes: bool = True) -> list[Task]:
        """One level: axis alignment, approach axis at the cylinder axis, point on ``cylinder``, the plane(s)."""
        env, g = self.envelope, float(self.gains.envelope)
        ee = self.robot.ee_link
        guard = math.radians(env.hemisphere_deg)
        # Each axis goal twice: full-rank equalities that a cascade can pin at the goal, and wide
        # inequality guards (inactive near it) that pick the hemisphere: z up, approach towards the axis.
        tasks = [
            Task("vertical_axis", AxisAlongDirection(ee, list(env.vertical_axis), UP), FirstOrder(g)),
            Task("vertical_side", AxisAlignment(ee, list(env.vertical_axis), UP, max_angle=guard), FirstOrder(g)),
            Task("approach_axis", AxisRadialToLine(ee, list(env.approach_axis), cylinder.line), FirstOrder(g)),
            Task("approach_side", AxisPointsAtLine(ee, list(env.approach_axis), cylinder.line, max_angle=guard),
                 FirstOrder(g)),
            Task("on_cylinder", PointOnCylinder(cylinder, "on"), FirstOrder(g)),
        ]
        if planes:
            if env.plane_height is not None:
                tasks.append(Task("on_plane", PointOnPlane(Plane(_UP, float(env.plane_height)), "on"), FirstOrder(g)))
            else:
                lo, hi = env.heights()
                tasks.append(Task("between_planes", PointBetweenPlanes(UP, lo, hi), FirstOrder(g)))
        return tasks


def build_grasp(spec: GraspSpec | Mapping[str, Any], robot: Robot, solver: str | Mapping[str, Any] = "proxsuite",
                damping: float = 1e-4) -> GraspSetup:
    """Scene (table + dynamic object), envelope hierarchy with the policy slot, and kernel layout.

    spec: a :class:`GraspSpec` (or a config mapping, read by ``GraspSpec.from_config``).
    """
    if not isinstance(spec, GraspSpec):
        spec = GraspSpec.from_config(spec)
    if spec.start_q is None:
        q0 = robot.q_home.clone()
    else:
        q0 = torch.tensor(spec.start_q, dtype=torch.float64)
        if q0.numel() != robot.n_dof:
            raise ConfigError(f"exp.start_q must have {robot.n_dof} numbers, got {list(spec.start_q)}")
    obj = build_object(spec.object)
    name = spec.object.name
    table = Box(torch.tensor(spec.table.center, dtype=torch.float64),
                torch.tensor(spec.table.half_extents, dtype=torch.float64))
    env = spec.envelope
    axial = env.axial
    axis_point = obj.to_world(torch.tensor(env.axis_point, dtype=torch.float64)) if env.axis_point is not None \
        else torch.tensor(obj.position, dtype=torch.float64)
    axis_point = axis_point.clone()
    axis_point[2] = 0.0
    r_out, r_in = env.outer_radius, env.inner_radius
    outer, inner = Cylinder(axis_point, _UP, r_out), Cylinder(axis_point, _UP, r_in)
    principal = Line(obj.to_world(torch.tensor(spec.object.principal_point, dtype=torch.float64)),
                     obj.rotation @ torch.tensor(spec.object.principal_direction, dtype=torch.float64))
    scene = Scene(robot.name, obstacles={"table": table}, objects={name: obj},
                  extra={"grasp_envelope": {"axis_point": axis_point.tolist(), "outer_radius": r_out,
                                            "inner_radius": r_in, "heights": list(env.heights()),
                                            "principal_axis": {
                                                "point": principal.point.tolist(),
                                                "direction": principal.direction.tolist()}}})

    # Kernels on the outer cylinder over the reachable angles (and heights for the toy).
    counts = tuple(spec.kernel_counts)
    angles = tuple(math.radians(a) for a in spec.kernel_angle_deg)
    heights = env.heights()
    if axial:
        if len(counts) != 2:
            raise InputError(f"exp.kernels.counts must be [n_angle, n_height] for a 2-D search, got {list(counts)}")
    else:
        if len(counts) != 1:
            raise InputError(f"exp.kernels.counts must be [n_angle] for a 1-D search, got {list(counts)}")
        counts = (counts[0], 1)
    grid = cylinder_grid(axis_point, UP, r_out, angles, heights, counts, ref_dir=(1.0, 0.0, 0.0))
    dims = 3 if axial else 2
    centers = grid.points[:, :dims].clone()
    lo, hi = centers.min(0).values, centers.max(0).values
    pad = (hi - lo < 1e-6).to(lo.dtype) * 0.05  # a flat dimension (box height) still gets a range for an MLP
    lo, hi = lo - pad, hi + pad

    def to_state(p: torch.Tensor) -> torch.Tensor:
        return p[..., :dims]

    setup = GraspSetup(robot, scene, q0, principal.point.clone(), centers, counts if axial else counts[:1],
                       lo, hi, 2 if axial else 1, to_state, name, principal, outer, inner, axial,
                       (1.0, 0.0, 0.0), table, env, spec.gains, spec.joint_margin,
                       spec.clearance_margin, spec.clearance_rows)
    out_dim = setup.out_dim
    slot = PolicyDynamics(lambda x: torch.zeros(x.shape[0], out_dim, dtype=x.dtype),
                          lambda kin: to_state(kin.ee_position()))
    move = Task(MOVE, CylinderTangentCoordinates(outer, ref_dir=setup.ref_dir, axial=axial), slot)
    # Safety = joint limits and table clearance; the envelope converges from the start pose (slack by design).
    setup.hierarchy = TaskHierarchy(robot, [*setup.safety_tasks(), setup.envelope_tasks(outer), move],
                                    solver=solver, damping=damping, safety_levels=SAFETY_LEVELS)
    return setup


@dataclass
class GraspBatch(RolloutBatch):
    """A batch of roll-outs with the grasp phase that followed them (``GraspRunner.after_rollout``)."""

    grasp: GraspOutcome = field(kw_only=True)


def grasp_score(setup: GraspSetup, exp: DictConfig, batch: GraspBatch) -> tuple[torch.Tensor, ...]:
    """Eq. 9 at the end of the roll-out (after the grasp phase, ``batch.grasp``); the reward-to-go of a
    terminal-only reward is R at every step. d: the final gripper point's distance to the principal axis."""
    d = setup.principal.distance(batch.final_ee)
    rw = exp.reward
    R = grasp_reward(d, ~batch.grasp.success, float(rw.eta1), float(rw.eta2))
    Q = R.unsqueeze(1).expand(-1, batch.q.shape[1]).clone()
    return d, Q, R, batch.grasp.success.clone()


class GraspRunner(TrialRunner):
    """The reach trial protocol with grasp roll-outs: envelope hierarchy, grasp phase, eq. 9."""

    def __init__(self, cfg, out_dir, writer_factory=None, **kwargs):
        if cfg.sim.name != "bullet":
            raise ConfigError(f"exp.kind=grasp needs sim=bullet (the grasp is judged by PyBullet physics), "
                             f"got sim={cfg.sim.name}")
        super().__init__(cfg, out_dir, writer_factory, **kwargs)
        if self.differentiable:
            self.close()
            raise ConfigError(f"learner={cfg.learner.name!r} needs gradients through the simulator; exp.kind=grasp "
                              "is judged by PyBullet physics, which has none")
        self.grasp = GraspPhase(self.setup, self.exp.grasp, self.dt, solver=self.solver_spec,
                                damping=float(cfg.solver.damping))

    @property
    def solver_spec(self) -> dict:
        """As the runner's, with ``exp.solver_backend`` as the backend when set (the grasp configs pick DAQP)."""
        spec = super().solver_spec
        return {**spec, "backend": self.exp.get("solver_backend") or spec["backend"]}

    def after_rollout(self, batch: RolloutBatch) -> GraspBatch:
        """Grasp in the worlds that still hold the roll-outs' final states; the grasp phase's table
        clearance counts like the roll-out's."""
        out = self.grasp.run(self.sim, batch.final_q)
        grasped = GraspBatch(**vars(batch), grasp=out)
        grasped.min_clearance = torch.minimum(batch.min_clearance, out.min_clearance)
        grasped.collided = batch.collided | (out.min_clearance < 0)
        return grasped


def pose_controller(setup: GraspSetup, angle_deg: float | torch.Tensor, height: float | torch.Tensor | None = None,
                    gain: float = 2.0, max_speed: float = 0.1) -> Callable[[torch.Tensor], torch.Tensor]:
    """A scripted policy for the slot: drive the gripper to ``angle_deg`` about the cylinder axis (and to
    ``height`` for a 2-D search), ė* = −gain·error clipped to ``max_speed``. angle_deg, height: floats or (B,).

    Used to grasp at known poses (tests, demos), with the same hierarchy the learned policy drives.
    """
    tangent = setup.hierarchy.task(MOVE).definition
    if not isinstance(tangent, CylinderTangentCoordinates):
        raise InputError(f"pose_controller: task {MOVE!r} measures {type(tangent).__name__}, not the "
                         "CylinderTangentCoordinates of build_grasp")
    target = torch.deg2rad(torch.as_tensor(angle_deg, dtype=torch.float64)).reshape(-1)
    z: torch.Tensor | None = None   # the height to drive to: a 2-D search only
    if setup.axial:
        if height is None:
            raise InputError("pose_controller: a 2-D (toy) setup needs a height")
        z = torch.as_tensor(height, dtype=torch.float64).reshape(-1)
    R = setup.outer.radius

    def policy(x: torch.Tensor) -> torch.Tensor:
        p = x if x.shape[1] == 3 else torch.cat([x, torch.zeros_like(x[:, :1])], 1)
        err = tangent.angle(p) - target.to(x)
        err = torch.atan2(torch.sin(err), torch.cos(err))  # shortest way round
        out = [(-gain * R * err).clamp(-max_speed, max_speed)]
        if z is not None:
            out.append((-gain * (x[:, 2] - z.to(x))).clamp(-max_speed, max_speed))
        return torch.stack(out, 1)

    return policy
