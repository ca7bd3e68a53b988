"""Geometric primitives that tasks are defined over and scenes are built from.

Every primitive holds float tensors and offers batched queries on points
``x (..., 3)``. Signed distances are positive outside, negative inside, so an
avoidance task can ask for ``distance - radius - margin >= 0``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, Protocol, Self

import numpy.typing as npt
import torch

from ._constants import constant
from .errors import InputError

_DTYPE = torch.float64

#: A vector as given: a tensor, or anything ``torch.as_tensor`` reads.
VectorLike = torch.Tensor | npt.ArrayLike


def _vec(value: VectorLike, name: str, size: int = 3) -> torch.Tensor:
    t = torch.as_tensor(value, dtype=_DTYPE).reshape(-1)
    if t.numel() != size:
        raise InputError(f"{name} must have {size} elements, got shape {tuple(torch.as_tensor(value).shape)}")
    if not torch.isfinite(t).all():
        raise InputError(f"{name} must be finite, got {t.tolist()}")
    return t


def _unit(value: VectorLike, name: str) -> torch.Tensor:
    t = _vec(value, name)
    norm = t.norm()
    if norm < 1e-12:
        raise InputError(f"{name} must be a non-zero vector, got {t.tolist()}")
    return t / norm


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not v > 0:
        raise InputError(f"{name} must be positive, got {v}")
    return v


def axis_rotation(axis: str, degrees: float) -> torch.Tensor:
    """Rotation matrix (3,3) of ``degrees`` about the world axis "x", "y" or "z"."""
    if axis not in ("x", "y", "z"):
        raise InputError(f"axis must be 'x', 'y' or 'z', got {axis!r}")
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    R = torch.eye(3, dtype=_DTYPE)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def quaternion_to_matrix(quat_xyzw: VectorLike) -> torch.Tensor:
    """Rotation matrix (3,3) of a unit quaternion given as (x, y, z, w), PyBullet's order."""
    x, y, z, w = (_vec(quat_xyzw, "quaternion", 4) / _vec(quat_xyzw, "quaternion", 4).norm()).tolist()
    return torch.tensor(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ],
        dtype=_DTYPE,
    )


def matrix_to_quaternion(R: torch.Tensor) -> list[float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, numerically safe branch)."""
    m = R.tolist()
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0:
        s = 2.0 * (tr + 1.0) ** 0.5
        w, x, y, z = 0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s
    elif m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = 2.0 * (1.0 + m[0][0] - m[1][1] - m[2][2]) ** 0.5
        w, x, y, z = (m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s
    elif m[1][1] > m[2][2]:
        s = 2.0 * (1.0 + m[1][1] - m[0][0] - m[2][2]) ** 0.5
        w, x, y, z = (m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s
    else:
        s = 2.0 * (1.0 + m[2][2] - m[0][0] - m[1][1]) ** 0.5
        w, x, y, z = (m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s
    return [x, y, z, w]


class _HasDistance(Protocol):
    """A primitive with a signed distance (not every one: Point and Line have none)."""

    def signed_distance(self, x: torch.Tensor) -> torch.Tensor: ...

    def distance_gradient(self, x: torch.Tensor) -> torch.Tensor: ...


@dataclass(frozen=True)
class _Primitive:
    """Shared helpers: moving all tensor fields to a device/dtype, distance with gradient."""

    def distance_and_gradient(self: _HasDistance, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.signed_distance(x), self.distance_gradient(x)

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> Self:
        changes = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, torch.Tensor):
                changes[f.name] = v.to(device=device, dtype=dtype or v.dtype)
        return replace(self, **changes)

    def _like(self, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        if t.dtype is x.dtype and t.device == x.device:   # what .to() would return, without its dispatch
            return t
        return t.to(device=x.device, dtype=x.dtype)


@dataclass(frozen=True)
class Point(_Primitive):
    p: torch.Tensor

    def __post_init__(self) -> None:
        object.__setattr__(self, "p", _vec(self.p, "Point.p"))


@dataclass(frozen=True)
class Line(_Primitive):
    """Infinite line through ``point`` along the unit ``direction``."""

    point: torch.Tensor
    direction: torch.Tensor

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec(self.point, "Line.point"))
        object.__setattr__(self, "direction", _unit(self.direction, "Line.direction"))

    def offset(self, x: torch.Tensor) -> torch.Tensor:
        """Vector from the closest point on the line to x, (..., 3)."""
        d = self._like(x, self.direction)
        r = x - self._like(x, self.point)
        return r - (r @ d).unsqueeze(-1) * d

    def distance(self, x: torch.Tensor) -> torch.Tensor:
        return self.offset(x).norm(dim=-1)


@dataclass(frozen=True)
class Plane(_Primitive):
    """Points x with normal·x = offset; the normal side is 'above' (positive distance)."""

    normal: torch.Tensor
    offset: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "normal", _unit(self.normal, "Plane.normal"))
        object.__setattr__(self, "offset", float(self.offset))

    @classmethod
    def through(cls, point: VectorLike, normal: VectorLike) -> Plane:
        n = _unit(normal, "Plane.normal")
        return cls(n, float(n @ _vec(point, "Plane.point")))

    def signed_distance(self, x: torch.Tensor) -> torch.Tensor:
        return x @ self._like(x, self.normal) - self.offset

    def distance_gradient(self, x: torch.Tensor) -> torch.Tensor:
        return self._like(x, self.normal).expand(x.shape)


@dataclass(frozen=True)
class Sphere(_Primitive):
    center: torch.Tensor
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec(self.center, "Sphere.center"))
        object.__setattr__(self, "radius", _positive(self.radius, "Sphere.radius"))

    def signed_distance(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self._like(x, self.center)).norm(dim=-1) - self.radius

    def distance_gradient(self, x: torch.Tensor) -> torch.Tensor:
        r = x - self._like(x, self.center)
        return r / r.norm(dim=-1, keepdim=True).clamp_min(1e-12)


@dataclass(frozen=True)
class Cylinder(_Primitive):
    """Infinite cylinder of ``radius`` around the line (point, axis)."""

    point: torch.Tensor
    axis: torch.Tensor
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", _vec(self.point, "Cylinder.point"))
        object.__setattr__(self, "axis", _unit(self.axis, "Cylinder.axis"))
        object.__setattr__(self, "radius", _positive(self.radius, "Cylinder.radius"))

    @property
    def line(self) -> Line:
        return Line(self.point, self.axis)

    def signed_distance(self, x: torch.Tensor) -> torch.Tensor:
        return self.line.offset(x).norm(dim=-1) - self.radius

    def distance_gradient(self, x: torch.Tensor) -> torch.Tensor:
        r = self.line.offset(x)
        return r / r.norm(dim=-1, keepdim=True).clamp_min(1e-12)


@dataclass(frozen=True)
class Box(_Primitive):
    """Oriented box: ``center``, ``half_extents`` along its own axes, ``rotation`` box->world."""

    center: torch.Tensor
    half_extents: torch.Tensor
    rotation: torch.Tensor | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec(self.center, "Box.center"))
        h = _vec(self.half_extents, "Box.half_extents")
        if not (h > 0).all():
            raise InputError(f"Box.half_extents must be positive, got {h.tolist()}")
        object.__setattr__(self, "half_extents", h)
        R = torch.eye(3, dtype=_DTYPE) if self.rotation is None else torch.as_tensor(self.rotation, dtype=_DTYPE)
        if R.shape != (3, 3):
            raise InputError(f"Box.rotation must be (3,3), got {tuple(R.shape)}")
        if (R.T @ R - torch.eye(3, dtype=_DTYPE)).abs().max() > 1e-6:
            raise InputError("Box.rotation must be a rotation matrix (orthonormal)")
        object.__setattr__(self, "rotation", R)

    def _local(self, x: torch.Tensor) -> torch.Tensor:
        R = self.rotation
        assert R is not None   # __post_init__ sets it (the identity when not given)
        return (x - self._like(x, self.center)) @ self._like(x, R)

    def signed_distance(self, x: torch.Tensor) -> torch.Tensor:
        """Exact signed distance to the box surface."""
        q = self._local(x).abs() - self._like(x, self.half_extents)
        outside = q.clamp_min(0).norm(dim=-1)
        inside = q.max(dim=-1).values.clamp_max(0)
        return outside + inside

    def distance_gradient(self, x: torch.Tensor) -> torch.Tensor:
        """Unit gradient of the signed distance (world frame), (..., 3).

        Outside it points from the closest surface point to x; inside, along the
        face normal of the nearest face. It is discontinuous only on the box's
        medial surfaces, where any choice is a valid subgradient.
        """
        return self.distance_and_gradient(x)[1]

    def distance_and_gradient(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Signed distance (...) and its unit gradient (..., 3) from one change of frame."""
        local = self._local(x)
        q = local.abs() - self._like(x, self.half_extents)
        # ±1 from where() on 0-dim tensors of x's dtype, and the face normals as rows of an identity
        # (= one_hot(...).to(dtype)): the same values in fewer ops than where(.., 1.0, -1.0).to(dtype).
        one, minus_one, eye = constant("box_signs", x, _box_signs)
        sign = torch.where(local >= 0, one, minus_one)
        out = q.clamp_min(0) * sign
        out_norm = out.norm(dim=-1, keepdim=True)
        inside = q.max(dim=-1)
        face = eye[inside.indices] * sign
        # where() keeps out / out_norm only where out_norm > 1e-12, and there clamp_min(1e-12) is out_norm
        # itself: the clamp only keeps the gradient of the discarded 0/0 finite, so it runs under autograd only.
        unit = out / (out_norm.clamp_min(1e-12) if out_norm.requires_grad else out_norm)
        g_local = torch.where(out_norm > 1e-12, unit, face)
        distance = out_norm.squeeze(-1) + inside.values.clamp_max(0)
        R = self.rotation
        assert R is not None   # __post_init__ sets it
        return distance, g_local @ self._like(x, R).T


def _box_signs(dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    return (torch.tensor(1.0, dtype=dtype, device=device), torch.tensor(-1.0, dtype=dtype, device=device),
            torch.eye(3, dtype=dtype, device=device))


def primitive_to_dict(name: str, prim: _Primitive) -> dict[str, Any]:
    """The scene.json entry of an obstacle (orientations as quaternions x, y, z, w)."""
    if isinstance(prim, Box):
        assert prim.rotation is not None   # Box.__post_init__ sets it
        return {"name": name, "type": "box", "position": prim.center.tolist(),
                "orientation": matrix_to_quaternion(prim.rotation), "half_extents": prim.half_extents.tolist()}
    if isinstance(prim, Sphere):
        return {"name": name, "type": "sphere", "position": prim.center.tolist(), "radius": prim.radius}
    if isinstance(prim, Plane):
        return {"name": name, "type": "plane", "normal": prim.normal.tolist(), "offset": prim.offset}
    if isinstance(prim, Cylinder):
        return {"name": name, "type": "cylinder", "position": prim.point.tolist(), "axis": prim.axis.tolist(),
                "radius": prim.radius}
    raise TypeError(f"obstacle {name!r}: no scene.json form for {type(prim).__name__}")


def primitive_from_dict(d: Mapping[str, Any]) -> Box | Sphere | Plane | Cylinder:
    """Inverse of :func:`primitive_to_dict`; raises naming the obstacle on bad entries."""
    kind = d.get("type")
    name = d.get("name", "?")
    try:
        if kind == "box":
            return Box(d["position"], d["half_extents"], quaternion_to_matrix(d.get("orientation", [0, 0, 0, 1])))
        if kind == "sphere":
            return Sphere(d["position"], d["radius"])
        if kind == "plane":
            return Plane(d["normal"], d["offset"])
        if kind == "cylinder":
            return Cylinder(d["position"], d["axis"], d["radius"])
    except KeyError as err:
        raise InputError(f"obstacle {name!r} of type {kind!r} lacks key {err}") from None
    raise InputError(f"obstacle {name!r}: unknown type {kind!r} (box, sphere, plane, cylinder)")
