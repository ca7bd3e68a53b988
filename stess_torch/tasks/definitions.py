"""Task definitions: what a task measures.

A definition maps the robot's kinematics to ``TaskRows``: the task function
e(q) (B,m), its Jacobian J = ∂e/∂q (B,m,n) and the interval [e_lower, e_upper]
that e should lie in. How fast e should move there is the job of a dynamics
(``tasks.dynamics``), as in HiQP.

Point tasks act on a point fixed on a link; ``link=None`` means the robot's
end-effector point (``ee_link`` + ``tcp_offset``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import torch

from ..errors import InputError
from ..geometry import Box, Cylinder, Line, Plane, Sphere
from ..robot.kinematics import rows_extension
from .._constants import constant, derived
from .rows import TaskRows

if TYPE_CHECKING:   # annotations only: the robot module needs none of these
    from ..robot import Kinematics

INF = math.inf


class TaskDefinition:
    """Base class: subclasses implement ``compute(kin) -> TaskRows``."""

    dim: int

    def compute(self, kin: Kinematics) -> TaskRows:  # pragma: no cover - interface
        raise NotImplementedError


def _interval(like: torch.Tensor, lower: float, upper: float, m: int):
    """(lo (1,m), hi (1,m), both (2,1,m)): a task's target interval, ``TaskRows``' last three arguments.

    Constant: built once per (bounds, m, dtype, device) and shared by every step (_constants.py).
    """
    def make(dtype, device):
        both = torch.empty((2, 1, m), dtype=dtype, device=device)
        both[0].fill_(lower)
        both[1].fill_(upper)
        return both[0], both[1], both

    # float.hex keeps 0.0 and -0.0 apart (they are equal as keys)
    return constant(("interval", float(lower).hex(), float(upper).hex(), m), like, make)


class _PointTask(TaskDefinition):
    """Shared: the position and Jacobian of the task's point."""

    def __init__(self, link: str | None = None, point=None):
        self.link = link
        self.point = None if point is None else torch.as_tensor(point, dtype=torch.float64)

    def _point(self, kin: Kinematics):
        if self.link is None:
            return kin.ee_position(), kin.ee_jacobian()
        return kin.position(self.link, self.point), kin.point_jacobian(self.link, self.point)


class PointPosition(_PointTask):
    """Point–point (reach): e = p − target, wanted 0 (3 equality rows)."""

    dim = 3

    def __init__(self, target, link: str | None = None, point=None):
        super().__init__(link, point)
        self.target = torch.as_tensor(target, dtype=torch.float64).reshape(3)

    def compute(self, kin: Kinematics) -> TaskRows:
        p, Jp = self._point(kin)
        e = p - self.target.to(p)
        return TaskRows(e, Jp, *_interval(e, 0.0, 0.0, 3))


class PointCoordinates(_PointTask):
    """Coordinates of a point along given directions: e = D p, J = D J_p, no target.

    The movement task that a policy drives: ``directions`` (k,3) span the space the
    policy acts in (identity for Cartesian reaching, a plane's basis for a 2-D search).
    """

    def __init__(self, directions=None, link: str | None = None, point=None):
        super().__init__(link, point)
        D = torch.eye(3, dtype=torch.float64) if directions is None else torch.as_tensor(directions, dtype=torch.float64)
        if D.ndim != 2 or D.shape[1] != 3:
            raise InputError(f"PointCoordinates.directions must be (k,3), got {tuple(D.shape)}")
        self.directions = D
        self.dim = D.shape[0]

    def compute(self, kin: Kinematics) -> TaskRows:
        p, Jp = self._point(kin)
        D = self.directions.to(p)
        e = p @ D.T
        return TaskRows(e, D @ Jp, *_interval(e, -INF, INF, self.dim))


class PointOnPlane(_PointTask):
    """Point on / above / below a plane: e = n·p − d, wanted = 0, ≥ 0 or ≤ 0."""

    dim = 1
    _SIDES = {"on": (0.0, 0.0), "above": (0.0, INF), "below": (-INF, 0.0)}

    def __init__(self, plane: Plane, side: str = "on", link: str | None = None, point=None, margin: float = 0.0):
        super().__init__(link, point)
        if side not in self._SIDES:
            raise InputError(f"PointOnPlane.side must be one of {sorted(self._SIDES)}, got {side!r}")
        self.plane, self.side, self.margin = plane, side, float(margin)

    def compute(self, kin: Kinematics) -> TaskRows:
        p, Jp = self._point(kin)
        n = self.plane.normal.to(p)
        e = (self.plane.signed_distance(p)).unsqueeze(-1)
        lo, hi = self._SIDES[self.side]
        # The margin keeps the point that far off the plane on the wanted side.
        lo = lo + self.margin if self.side == "above" else lo
        hi = hi - self.margin if self.side == "below" else hi
        return TaskRows(e, (n @ Jp).unsqueeze(1), *_interval(e, lo, hi, 1))


class PointBetweenPlanes(_PointTask):
    """Point between two parallel planes n·p = lower_offset and n·p = upper_offset."""

    dim = 1

    def __init__(self, normal, lower_offset: float, upper_offset: float, link: str | None = None, point=None):
        super().__init__(link, point)
        if not upper_offset >= lower_offset:
            raise InputError(f"PointBetweenPlanes: upper_offset {upper_offset} < lower_offset {lower_offset}")
        self.plane = Plane(normal, lower_offset)
        self.width = float(upper_offset - lower_offset)

    def compute(self, kin: Kinematics) -> TaskRows:
        p, Jp = self._point(kin)
        e = self.plane.signed_distance(p).unsqueeze(-1)
        return TaskRows(e, (self.plane.normal.to(p) @ Jp).unsqueeze(1), *_interval(e, 0.0, self.width, 1))


class PointOnCylinder(_PointTask):
    """Point on / inside / outside an infinite cylinder: e = ‖P⊥(p − c)‖ − R."""

    dim = 1
    _MODES = {"on": (0.0, 0.0), "inside": (-INF, 0.0), "outside": (0.0, INF)}

    def __init__(self, cylinder: Cylinder, mode: str = "on", link: str | None = None, point=None):
        super().__init__(link, point)
        if mode not in self._MODES:
            raise InputError(f"PointOnCylinder.mode must be one of {sorted(self._MODES)}, got {mode!r}")
        self.cylinder, self.mode = cylinder, mode

    def compute(self, kin: Kinematics) -> TaskRows:
        p, Jp = self._point(kin)
        r = self.cylinder.line.offset(p)
        rho = r.norm(dim=-1, keepdim=True)
        if (rho < 1e-9).any():
            raise InputError("PointOnCylinder: the point lies on the cylinder axis, the radial direction is undefined")
        e = rho - self.cylinder.radius
        # r is orthogonal to the axis, so d‖r‖/dp = (r/‖r‖)ᵀ.
        J = ((r / rho).unsqueeze(1) @ Jp)
        return TaskRows(e, J, *_interval(e, *self._MODES[self.mode], 1))


class PointOutsideSphere(_PointTask):
    """Point outside a sphere with a margin: e = ‖p − c‖ − R ≥ margin."""

    dim = 1

    def __init__(self, sphere: Sphere, margin: float = 0.0, link: str | None = None, point=None):
        super().__init__(link, point)
        self.sphere, self.margin = sphere, float(margin)

    def compute(self, kin: Kinematics) -> TaskRows:
        p, Jp = self._point(kin)
        e = self.sphere.signed_distance(p).unsqueeze(-1)
        J = self.sphere.distance_gradient(p).unsqueeze(1) @ Jp
        return TaskRows(e, J, *_interval(e, self.margin, INF, 1))


def _clearance_extension(who: str = "SphereClearance"):
    """The ``_clearance`` module (the C++ rows: SphereClearance's, and Kinematics' points when
    compiled_rows); ``InputError`` naming ``who`` and saying how to build it."""
    return rows_extension(who)


def _obstacle_parameters(o) -> tuple[int, list]:
    """(kind, values) of an obstacle for _clearance.cpp: its kind code and the values its parameter row
    holds, in order (box: centre, rotation, half extents; sphere: centre, radius; plane: normal, offset;
    cylinder: point, axis, radius)."""
    if isinstance(o, Box):
        return 0, [o.center, o.rotation, o.half_extents]
    if isinstance(o, Sphere):
        return 1, [o.center, o.radius]
    if isinstance(o, Plane):
        return 2, [o.normal, o.offset]
    return 3, [o.point, o.axis, o.radius]   # Cylinder: __init__ admits these four only


class SphereClearance(TaskDefinition):
    """Clearance of the robot's collision spheres from obstacles (avoidance with a margin).

    One row per (sphere, obstacle) pair: e = sd_o(c_s) − r_s ≥ margin, with
    J = ∇sd_o(c_s)ᵀ J_s. ``n_closest`` keeps only the k closest pairs per batch
    element: a fixed-size level whose QP objects can be reused across steps.

    On a robot with ``use_kinematics(..., compiled_rows=True)``, wherever its frames are CPU
    float64 with no gradient to carry (``kin.compiled_rows``: a compiled chain's, Pinocchio's
    or the C++ one's, and pytorch-kinematics' when q needs no gradient, in any mode), the
    rows are computed from those frames in C++ (``robot/kinematics/_clearance.cpp``; ~15x fewer µs at
    B = 1, ~4.2 -> ~0.95 µs an arm at B = 1024): equal to the torch rows to ~1e-12,
    not bit for bit, and with ``n_closest`` the kept rows come sorted by e (ties by row
    number), where the torch path's order is topk's. A step that needs gradients, or runs
    on a GPU or in float32, gets the torch rows. Without the built extension such a step
    raises ``InputError``.
    """

    def __init__(self, obstacles, radii, margin: float = 0.0, n_closest: int | None = None):
        self.obstacles = list(obstacles.values()) if isinstance(obstacles, dict) else list(obstacles)
        if not self.obstacles:
            raise InputError("SphereClearance needs at least one obstacle")
        for o in self.obstacles:
            if not isinstance(o, (Box, Sphere, Plane, Cylinder)):
                raise InputError(f"SphereClearance: unsupported obstacle type {type(o).__name__}")
        self.radii = torch.as_tensor(radii, dtype=torch.float64).reshape(-1)
        if self.radii.numel() == 0:
            raise InputError("SphereClearance: the robot has no collision spheres (robot.collision_spheres is empty)")
        self.margin = float(margin)
        total = self.radii.numel() * len(self.obstacles)
        if n_closest is not None and not 1 <= n_closest <= total:
            raise InputError(f"SphereClearance.n_closest must be in [1, {total}], got {n_closest}")
        self.n_closest = n_closest
        self.dim = n_closest or total

    @classmethod
    def for_robot(cls, robot, obstacles, margin: float = 0.0, n_closest: int | None = None):
        return cls(obstacles, [s.radius for s in robot.collision_spheres], margin, n_closest)

    def clearances(self, centers: torch.Tensor) -> torch.Tensor:
        """(B, S·O) clearance of each sphere from each obstacle, obstacle-major."""
        r = self.radii.to(centers)
        return torch.cat([o.signed_distance(centers) - r for o in self.obstacles], dim=1)

    def compute(self, kin: Kinematics) -> TaskRows:
        if kin.compiled_rows:
            return self._compiled_rows(kin)
        c = kin.sphere_centers()  # (B,S,3)
        S = self.radii.numel()
        if c.ndim != 3:   # an unbatched kinematics would misread (S,3) as (B,S)
            raise InputError("SphereClearance: needs a batched kinematics, robot.kinematics(q) with q of shape "
                             f"(B, {kin.tables.n_dof}); got sphere centres of shape {tuple(c.shape)}")
        if c.shape[1] != S:
            raise InputError(f"SphereClearance: {S} radii but the kinematics has {c.shape[1]} spheres")
        r = self.radii.to(c)
        if len(self.obstacles) == 1:   # one obstacle (the plate): no concatenation, ~2 torch ops less a step
            d, grads = self.obstacles[0].distance_and_gradient(c)
            e = d - r                                     # (B,S)
        else:
            pairs = [o.distance_and_gradient(c) for o in self.obstacles]
            e = torch.cat([d - r for d, _ in pairs], dim=1)  # (B,S·O)
            grads = torch.cat([g for _, g in pairs], dim=1)  # (B,S·O,3)
        if self.n_closest is not None:
            # Select first, so only the kept rows pay for their Jacobian.
            idx = e.topk(self.n_closest, dim=1, largest=False, sorted=False).indices
            e = e.gather(1, idx)
            grads = grads.gather(1, idx.unsqueeze(-1).expand(-1, -1, 3))
            # The Jacobians of the kept spheres only (8 of YuMi's 21 in Exp 2); with one obstacle the
            # row is the sphere's number already (idx < S).
            Jsel = kin.sphere_jacobians(idx if len(self.obstacles) == 1 else idx % S)
        else:
            Jc = kin.sphere_jacobians()   # (B,S,3,n)
            sphere = torch.arange(S, device=c.device).repeat(len(self.obstacles)).expand(c.shape[0], -1)
            Jsel = Jc.gather(1, sphere[..., None, None].expand(-1, -1, 3, Jc.shape[-1]))
        J = (grads.unsqueeze(2) @ Jsel).squeeze(2)  # (B,rows,n)
        return TaskRows(e, J, *_interval(e, self.margin, INF, self.dim))

    def _compiled_rows(self, kin) -> TaskRows:
        """The rows in C++ from the kinematics' frames (kin._frames_np; an unbatched one gives B = 1 rows)."""
        t = kin.tables
        t.require_spheres()
        kinds, params, radii = self._obstacle_arrays()
        try:
            e, J = _clearance_extension().rows(
                kin._frames_np, t.sphere_frames_np, t.sphere_local3_np, radii, kinds, params, self.n_closest,
                t.dof_frames_np, t.dof_axes_np, t.dof_revolute_np, t.ancestors_np)
        except ValueError as err:   # shapes, counts: the C++ names the argument
            raise InputError(f"SphereClearance, compiled_rows=True: {err}") from None
        e = torch.from_numpy(e)
        return TaskRows(e, torch.from_numpy(J), *_interval(e, self.margin, INF, self.dim))

    def _obstacle_arrays(self):
        """(kinds (O,), params (O,15), radii (S,)) for the C++ rows: built again only when the radii or an
        obstacle are replaced or one of their tensors changed in place (the viewer's demo moves its plate
        with center.add_); a replaced obstacle brings new tensors (frozen dataclasses)."""
        described = [_obstacle_parameters(o) for o in self.obstacles]
        sources = (self.radii, *(v for _, values in described for v in values if isinstance(v, torch.Tensor)))

        def make():
            params = np.zeros((len(described), 15))
            for i, (_, values) in enumerate(described):
                row = np.concatenate([torch.as_tensor(v, dtype=torch.float64).detach().cpu().numpy().reshape(-1)
                                      for v in values])
                params[i, :row.size] = row
            kinds = np.array([kind for kind, _ in described], dtype=np.int64)
            return kinds, params, np.ascontiguousarray(self.radii.detach().cpu().numpy(), dtype=np.float64)

        return derived(self, "_obstacle_cache", sources, self.radii, make)


class AxisAlignment(TaskDefinition):
    """Axis–axis alignment: e = a·v for a link axis a and a fixed direction v, wanted ≥ cos(max_angle)."""

    dim = 1

    def __init__(self, link: str, axis, direction, max_angle: float = 0.0):
        self.link = link
        self.axis_local = torch.as_tensor(axis, dtype=torch.float64).reshape(3)
        v = torch.as_tensor(direction, dtype=torch.float64).reshape(3)
        self.direction = v / v.norm()
        self.cos_max = math.cos(max_angle)

    def compute(self, kin: Kinematics) -> TaskRows:
        a, Ja = kin.axis(self.link, self.axis_local), kin.axis_jacobian(self.link, self.axis_local)
        v = self.direction.to(a)
        e = (a @ v).unsqueeze(-1)
        return TaskRows(e, (v @ Ja).unsqueeze(1), *_interval(e, self.cos_max, INF, 1))


class AxisPointsAtLine(_PointTask):
    """A link axis pointing at a line: e = a·u ≥ cos(max_angle), u the unit vector
    from the point p perpendicular onto the line (the gripper approach axis aimed at
    a cylinder's axis)."""

    dim = 1

    def __init__(self, axis_link: str, axis, line: Line, max_angle: float = 0.0, link: str | None = None, point=None):
        super().__init__(link, point)
        self.axis_link = axis_link
        self.axis_local = torch.as_tensor(axis, dtype=torch.float64).reshape(3)
        self.line = line
        self.cos_max = math.cos(max_angle)

    def compute(self, kin: Kinematics) -> TaskRows:
        p, Jp = self._point(kin)
        a, Ja = kin.axis(self.axis_link, self.axis_local), kin.axis_jacobian(self.axis_link, self.axis_local)
        r = self.line.offset(p)
        rho = r.norm(dim=-1, keepdim=True)
        if (rho < 1e-9).any():
            raise InputError("AxisPointsAtLine: the point lies on the line, the direction to it is undefined")
        r_hat = r / rho
        u = -r_hat
        # du/dp = −(P⊥ − r̂ r̂ᵀ)/‖r‖ with P⊥ the projector orthogonal to the line.
        d = self.line.direction.to(p)
        P = torch.eye(3, dtype=p.dtype, device=p.device) - torch.outer(d, d)
        du_dp = -(P - r_hat.unsqueeze(-1) * r_hat.unsqueeze(-2)) / rho.unsqueeze(-1)
        e = (a * u).sum(-1, keepdim=True)
        J = (u.unsqueeze(1) @ Ja) + (a.unsqueeze(1) @ du_dp @ Jp)
        return TaskRows(e, J, *_interval(e, self.cos_max, INF, 1))


class JointPositions(TaskDefinition):
    """Joint limits: e = q, J = I, wanted in [q_lower + margin, q_upper − margin]."""

    def __init__(self, q_lower, q_upper, margin: float = 0.0):
        self.q_lower = torch.as_tensor(q_lower, dtype=torch.float64).reshape(1, -1) + margin
        self.q_upper = torch.as_tensor(q_upper, dtype=torch.float64).reshape(1, -1) - margin
        if (self.q_lower > self.q_upper).any():
            raise InputError(f"JointPositions: margin {margin} leaves an empty joint range")
        self.dim = self.q_lower.shape[1]

    @classmethod
    def for_robot(cls, robot, margin: float = 0.0):
        return cls(robot.q_lower, robot.q_upper, margin)

    def compute(self, kin: Kinematics) -> TaskRows:
        q = kin.q
        B, n = q.shape
        if n != self.dim:
            raise InputError(f"JointPositions: limits for {self.dim} joints but q has {n}")
        # The identity Jacobian (expanded to B) and the limits in q's dtype are constants: built once.
        J = constant(("eye", n, B), q, lambda dtype, device: torch.eye(n, dtype=dtype, device=device).expand(B, n, n))
        lo, hi, both = self._limits(q)
        return TaskRows(q, J, lo, hi, both)

    def _limits(self, like: torch.Tensor):
        """(q_lower, q_upper, both stacked (2,1,n)) in like's dtype and device, built again only when
        the limits are replaced or changed in place."""
        def make():
            both = torch.stack([self.q_lower.to(like), self.q_upper.to(like)])
            return both[0], both[1], both

        return derived(self, "_limits_cache", (self.q_lower, self.q_upper), like, make)


class CylinderTangentCoordinates(_PointTask):
    """Coordinates of a point in the tangent space of a cylinder: where a grasp-envelope policy acts.

    With the point held on the cylinder (and the gripper aimed at its axis) by
    higher levels, what is left free is the motion around the axis and along it.
    Rows: e_0 = R·φ, the arc length at the cylinder's radius R, φ the point's
    angle about the axis from ``ref_dir`` towards axis × ref_dir (in (−π, π]);
    with ``axial``, e_1 = (p − c)·a, the height along the axis.
    J_0 = (R/ρ)·t̂ᵀJ_p with t̂ = a × r̂ the azimuthal direction and ρ the point's
    distance from the axis, J_1 = aᵀJ_p; on the cylinder (ρ = R) the rows are the
    point's speed along the two tangent directions (m/s). No target interval.
    """

    def __init__(self, cylinder: Cylinder, ref_dir=(1.0, 0.0, 0.0), axial: bool = False,
                 link: str | None = None, point=None):
        super().__init__(link, point)
        a = cylinder.axis
        e1 = torch.as_tensor(ref_dir, dtype=torch.float64).reshape(3)
        e1 = e1 - (e1 @ a) * a
        if e1.norm() < 1e-9:
            raise InputError(f"CylinderTangentCoordinates.ref_dir {list(ref_dir)} is parallel to the cylinder axis")
        self.cylinder = cylinder
        self.e1 = e1 / e1.norm()
        self.e2 = torch.linalg.cross(a, self.e1)
        self.axial = bool(axial)
        self.dim = 2 if axial else 1

    def angle(self, p: torch.Tensor) -> torch.Tensor:
        """(...) angle φ of points p (..., 3) about the axis."""
        r = self.cylinder.line.offset(p)
        return torch.atan2(r @ self.e2.to(p), r @ self.e1.to(p))

    def compute(self, kin: Kinematics) -> TaskRows:
        p, Jp = self._point(kin)
        a, R = self.cylinder.axis.to(p), self.cylinder.radius
        r = self.cylinder.line.offset(p)
        rho = r.norm(dim=-1, keepdim=True)
        if (rho < 1e-9).any():
            raise InputError("CylinderTangentCoordinates: the point lies on the cylinder axis, its angle is undefined")
        t_hat = torch.linalg.cross(a.expand_as(r), r / rho, dim=-1)
        # ∇φ = t̂/ρ, so d(Rφ)/dp = (R/ρ) t̂.
        rows_e = [R * self.angle(p).unsqueeze(-1)]
        rows_J = [((R / rho) * t_hat).unsqueeze(1) @ Jp]
        if self.axial:
            rows_e.append(((p - self.cylinder.point.to(p)) @ a).unsqueeze(-1))
            rows_J.append(a.expand(p.shape[0], 1, 3) @ Jp)
        e, J = torch.cat(rows_e, 1), torch.cat(rows_J, 1)
        return TaskRows(e, J, *_interval(e, -INF, INF, self.dim))


class AxisAlongDirection(TaskDefinition):
    """A link axis along a fixed direction v: e = (a·u1, a·u2), wanted 0, with u1, u2 ⊥ v.

    The same goal as ``AxisAlignment`` with max_angle 0, but its 2 rows keep full
    rank at the goal (d(a·v) vanishes there, so a·v ≥ 1 turns into 0·q̇ ≥ ε, which a
    cascade cannot pin). a = −v is a goal too: pair it with an ``AxisAlignment``
    guard (a wide max_angle) to pick the hemisphere.
    """

    dim = 2

    def __init__(self, link: str, axis, direction):
        self.link = link
        self.axis_local = torch.as_tensor(axis, dtype=torch.float64).reshape(3)
        v = torch.as_tensor(direction, dtype=torch.float64).reshape(3)
        if v.norm() < 1e-12:
            raise InputError("AxisAlongDirection.direction must be a non-zero vector")
        v = v / v.norm()
        helper = torch.zeros(3, dtype=torch.float64)
        helper[int(torch.argmin(v.abs()))] = 1.0
        u1 = torch.linalg.cross(v, helper)
        u1 = u1 / u1.norm()
        self.direction = v
        self.basis = torch.stack([u1, torch.linalg.cross(v, u1)])  # (2,3), rows ⊥ v

    def compute(self, kin: Kinematics) -> TaskRows:
        a, Ja = kin.axis(self.link, self.axis_local), kin.axis_jacobian(self.link, self.axis_local)
        U = self.basis.to(a)
        e = a @ U.T
        return TaskRows(e, U @ Ja, *_interval(e, 0.0, 0.0, 2))


class AxisRadialToLine(_PointTask):
    """A link axis with no component around a line: e = a·t̂ = 0, t̂ = d × r̂ the tangent at p.

    t̂ is the direction around the line at the point p (r̂ the unit offset of p
    from the line, d the line's direction). With the axis also kept ⊥ d, the axis
    lies along ±r̂; an ``AxisPointsAtLine`` guard picks −r̂ (pointing at the line).
    Full rank at the goal, unlike a·(−r̂) ≥ 1.
    """

    dim = 1

    def __init__(self, axis_link: str, axis, line: Line, link: str | None = None, point=None):
        super().__init__(link, point)
        self.axis_link = axis_link
        self.axis_local = torch.as_tensor(axis, dtype=torch.float64).reshape(3)
        self.line = line

    def compute(self, kin: Kinematics) -> TaskRows:
        p, Jp = self._point(kin)
        a, Ja = kin.axis(self.axis_link, self.axis_local), kin.axis_jacobian(self.axis_link, self.axis_local)
        d = self.line.direction.to(p)
        r = self.line.offset(p)
        rho = r.norm(dim=-1, keepdim=True)
        if (rho < 1e-9).any():
            raise InputError("AxisRadialToLine: the point lies on the line, the direction around it is undefined")
        t_hat = torch.linalg.cross(d.expand_as(r), r / rho, dim=-1)
        # t̂ = d × r/‖r‖ with r = P⊥(p − c): dt̂/dp = [d]ₓ (P⊥ − r̂ r̂ᵀ)/‖r‖ (P⊥ r = r).
        P = torch.eye(3, dtype=p.dtype, device=p.device) - torch.outer(d, d)
        r_hat = r / rho
        dr_hat = (P - r_hat.unsqueeze(-1) * r_hat.unsqueeze(-2)) / rho.unsqueeze(-1)
        dx = torch.zeros(3, 3, dtype=p.dtype, device=p.device)
        dx[0, 1], dx[0, 2], dx[1, 0], dx[1, 2], dx[2, 0], dx[2, 1] = -d[2], d[1], d[2], -d[0], -d[1], d[0]
        dt_dp = dx @ dr_hat
        e = (a * t_hat).sum(-1, keepdim=True)
        J = (t_hat.unsqueeze(1) @ Ja) + (a.unsqueeze(1) @ dt_dp @ Jp)
        return TaskRows(e, J, *_interval(e, 0.0, 0.0, 1))
