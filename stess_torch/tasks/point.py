"""Point tasks: a point of a link placed at a target, on/above/between planes, on a cylinder, or its coordinates."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch

from ..errors import InputError
from ..geometry import Cylinder, Plane
from .base import INF, Vector, _interval, _PointTask, vector3
from .rows import TaskRows

if TYPE_CHECKING:   # annotations only: the robot module needs none of these
    from ..robot import Kinematics


class PointPosition(_PointTask):
    """Point–point (reach): e = p − target, wanted 0 (3 equality rows)."""

    dim = 3

    def __init__(self, target: Vector, link: str | None = None, point: Vector | None = None) -> None:
        super().__init__(link, point)
        self.target = vector3(target, "PointPosition.target")

    def compute(self, kin: Kinematics) -> TaskRows:
        p, Jp = self._point(kin)
        e = p - self.target.to(p)
        return TaskRows(e, Jp, *_interval(e, 0.0, 0.0, 3))


class PointCoordinates(_PointTask):
    """Coordinates of a point along given directions: e = D p, J = D J_p, no target.

    The movement task that a policy drives: ``directions`` (k,3) span the space the
    policy acts in (identity for Cartesian reaching, a plane's basis for a 2-D search).
    """

    def __init__(self, directions: Sequence[Vector] | torch.Tensor | None = None, link: str | None = None,
                 point: Vector | None = None) -> None:
        super().__init__(link, point)
        D = (torch.eye(3, dtype=torch.float64) if directions is None
             else torch.as_tensor(directions, dtype=torch.float64))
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

    def __init__(self, plane: Plane, side: str = "on", link: str | None = None, point: Vector | None = None,
                 margin: float = 0.0) -> None:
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

    def __init__(self, normal: Vector, lower_offset: float, upper_offset: float, link: str | None = None,
                 point: Vector | None = None) -> None:
        super().__init__(link, point)
        if not upper_offset >= lower_offset:
            raise InputError(f"PointBetweenPlanes: upper_offset {upper_offset} < lower_offset {lower_offset}")
        self.plane = Plane(torch.as_tensor(normal, dtype=torch.float64), lower_offset)
        self.width = float(upper_offset - lower_offset)

    def compute(self, kin: Kinematics) -> TaskRows:
        p, Jp = self._point(kin)
        e = self.plane.signed_distance(p).unsqueeze(-1)
        return TaskRows(e, (self.plane.normal.to(p) @ Jp).unsqueeze(1), *_interval(e, 0.0, self.width, 1))


class PointOnCylinder(_PointTask):
    """Point on / inside / outside an infinite cylinder: e = ‖P⊥(p − c)‖ − R."""

    dim = 1
    _MODES = {"on": (0.0, 0.0), "inside": (-INF, 0.0), "outside": (0.0, INF)}

    def __init__(self, cylinder: Cylinder, mode: str = "on", link: str | None = None,
                 point: Vector | None = None) -> None:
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

    def __init__(self, cylinder: Cylinder, ref_dir: Vector = (1.0, 0.0, 0.0), axial: bool = False,
                 link: str | None = None, point: Vector | None = None) -> None:
        super().__init__(link, point)
        a = cylinder.axis
        e1 = vector3(ref_dir, "CylinderTangentCoordinates.ref_dir")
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
