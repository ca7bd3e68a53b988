"""Axis tasks: a link axis aligned with or along a direction, pointing at a line, or radial to it."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch

from ..errors import InputError
from ..geometry import Line
from .base import INF, TaskDefinition, Vector, _interval, _PointTask
from .rows import TaskRows

if TYPE_CHECKING:   # annotations only: the robot module needs none of these
    from ..robot import Kinematics


class AxisAlignment(TaskDefinition):
    """Axis–axis alignment: e = a·v for a link axis a and a fixed direction v, wanted ≥ cos(max_angle)."""

    dim = 1

    def __init__(self, link: str, axis: Vector, direction: Vector, max_angle: float = 0.0) -> None:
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


class AxisAlongDirection(TaskDefinition):
    """A link axis along a fixed direction v: e = (a·u1, a·u2), wanted 0, with u1, u2 ⊥ v.

    The same goal as ``AxisAlignment`` with max_angle 0, but its 2 rows keep full
    rank at the goal (d(a·v) vanishes there, so a·v ≥ 1 turns into 0·q̇ ≥ ε, which a
    cascade cannot pin). a = −v is a goal too: pair it with an ``AxisAlignment``
    guard (a wide max_angle) to pick the hemisphere.
    """

    dim = 2

    def __init__(self, link: str, axis: Vector, direction: Vector) -> None:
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


class AxisPointsAtLine(_PointTask):
    """A link axis pointing at a line: e = a·u ≥ cos(max_angle), u the unit vector
    from the point p perpendicular onto the line (the gripper approach axis aimed at
    a cylinder's axis)."""

    dim = 1

    def __init__(self, axis_link: str, axis: Vector, line: Line, max_angle: float = 0.0, link: str | None = None,
                 point: Vector | None = None) -> None:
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


class AxisRadialToLine(_PointTask):
    """A link axis with no component around a line: e = a·t̂ = 0, t̂ = d × r̂ the tangent at p.

    t̂ is the direction around the line at the point p (r̂ the unit offset of p
    from the line, d the line's direction). With the axis also kept ⊥ d, the axis
    lies along ±r̂; an ``AxisPointsAtLine`` guard picks −r̂ (pointing at the line).
    Full rank at the goal, unlike a·(−r̂) ≥ 1.
    """

    dim = 1

    def __init__(self, axis_link: str, axis: Vector, line: Line, link: str | None = None,
                 point: Vector | None = None) -> None:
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
