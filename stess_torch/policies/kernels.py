"""Kernel-center layouts: where the RBF kernels of a policy sit in its search space.

The paper spreads kernels evenly over the search space (sec. III): a box in
Cartesian space (reach, Exp. 1/2), a plane (Exp. 3) or a cylinder surface (the
grasp envelope). Each layout returns float64 tensors.

Surface layouts return a ``SurfaceGrid`` holding both the 3-D points and the
2-D surface coordinates of every center, so a policy can take either the
end-effector position (3-D) or its surface coordinates (2-D) as its state.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from ..errors import InputError
from .base import TensorLike

_DTYPE = torch.float64


class SurfaceGrid(NamedTuple):
    """Kernel centers on a 2-D surface embedded in 3-D.

    points: (M, 3) centers in the world frame.
    coords: (M, 2) the same centers in surface coordinates
            (plane: (a, b) with p = origin + a·u + b·v; cylinder: (angle, height)).
    counts: (n_first, n_second), the grid size along each surface coordinate.
    """

    points: torch.Tensor
    coords: torch.Tensor
    counts: tuple[int, int]


def _vector(value: TensorLike, name: str, size: int | None = None) -> torch.Tensor:
    t = torch.as_tensor(value, dtype=_DTYPE).reshape(-1)
    if size is not None and t.numel() != size:
        raise InputError(f"{name} must have {size} elements, got shape {tuple(torch.as_tensor(value).shape)}")
    if not torch.isfinite(t).all():
        raise InputError(f"{name} must be finite, got {t.tolist()}")
    return t


def _counts(counts: TensorLike, name: str, size: int) -> list[int]:
    c = [int(n) for n in torch.as_tensor(counts).reshape(-1).tolist()]
    if len(c) != size or any(n < 1 for n in c):
        raise InputError(f"{name} must be {size} integers >= 1, got {list(c)}")
    return c


def _range(value: TensorLike, name: str) -> tuple[float, float]:
    """A float e means (0, e); a pair means (lo, hi)."""
    t = _vector(value, name)
    if t.numel() == 1:
        return 0.0, float(t[0])
    if t.numel() == 2:
        return float(t[0]), float(t[1])
    raise InputError(f"{name} must be a float or a (lo, hi) pair, got shape {tuple(t.shape)}")


def _linspace(lo: float, hi: float, n: int) -> torch.Tensor:
    # One kernel on an axis sits in the middle, not at the lower edge.
    if n == 1:
        return torch.tensor([(lo + hi) / 2.0], dtype=_DTYPE)
    return torch.linspace(lo, hi, n, dtype=_DTYPE)


def _mesh(axes: list[torch.Tensor]) -> torch.Tensor:
    """All combinations of the axis values, first axis varying slowest: (prod n, d)."""
    grids = torch.meshgrid(*axes, indexing="ij")
    return torch.stack([g.reshape(-1) for g in grids], dim=-1)


def grid_centers(lower: TensorLike, upper: TensorLike, counts: TensorLike) -> torch.Tensor:
    """Centers evenly spread over the box [lower, upper] in any dimension d.

    lower, upper: (d,); counts: (d,) kernels per axis (edges included; an axis
    with one kernel gets it in the middle). Returns (prod(counts), d), the
    first axis varying slowest.
    """
    lo = _vector(lower, "lower")
    hi = _vector(upper, "upper", lo.numel())
    n = _counts(counts, "counts", lo.numel())
    if (hi < lo).any():
        raise InputError(f"upper must be >= lower elementwise, got lower={lo.tolist()}, upper={hi.tolist()}")
    return _mesh([_linspace(float(a), float(b), k) for a, b, k in zip(lo, hi, n, strict=True)])   # d each (checked)


def grid_for_count(lower: TensorLike, upper: TensorLike, n_kernels: int) -> tuple[torch.Tensor, tuple[int, ...]]:
    """The full grid over a box whose size is nearest to a requested kernel count.

    A full grid cannot hit every count (the paper's 249 kernels in 3-D is not a
    product of three integers spread evenly), so this picks, among grids with
    (about) equal spacing along every axis, i.e. ``counts[i] - 1`` proportional
    to the side length ``upper[i] - lower[i]``, the one whose size is closest
    to ``n_kernels`` (ties: the smaller grid). Flat axes get one kernel.

    Returns (centers (M, d), counts) so the caller can report the M it used.
    """
    lo = _vector(lower, "lower")
    hi = _vector(upper, "upper", lo.numel())
    if (hi < lo).any():
        raise InputError(f"upper must be >= lower elementwise, got lower={lo.tolist()}, upper={hi.tolist()}")
    if int(n_kernels) < 1:
        raise InputError(f"n_kernels must be >= 1, got {n_kernels}")
    target = int(n_kernels)
    sides = (hi - lo).tolist()
    longest = max(sides)
    if longest <= 0:
        counts = tuple(1 for _ in sides)
        return grid_centers(lo, hi, counts), counts

    best: tuple[int, ...] | None = None
    # The longest axis carries n_long kernels; the others follow at equal spacing.
    for n_long in range(1, target + 2):
        # The small epsilon keeps exact halves (6 * 0.3 / 0.4 = 4.5) from rounding down by float error.
        counts = tuple(max(1, math.floor(1 + (n_long - 1) * s / longest + 0.5 + 1e-9)) for s in sides)
        size = math.prod(counts)
        if best is None or abs(size - target) < abs(math.prod(best) - target):
            best = counts
        if size > target:
            break  # sizes only grow with n_long from here
    assert best is not None
    return grid_centers(lo, hi, best), best


def plane_basis(normal: TensorLike) -> tuple[torch.Tensor, torch.Tensor]:
    """Two orthonormal in-plane directions (u, v) for a plane normal, with u × v = n̂."""
    n = _vector(normal, "normal", 3)
    if n.norm() < 1e-12:
        raise InputError("normal must be a non-zero vector")
    n = n / n.norm()
    # Start from the world axis least aligned with n so the cross product is well conditioned.
    helper = torch.zeros(3, dtype=_DTYPE)
    helper[int(torch.argmin(n.abs()))] = 1.0
    u = torch.linalg.cross(helper, n)
    u = u / u.norm()
    v = torch.linalg.cross(n, u)
    return u, v


def _orthonormal_pair(u: TensorLike, v: TensorLike) -> tuple[torch.Tensor, torch.Tensor]:
    """Normalize u; make v orthogonal to u (Gram-Schmidt) and normalize it."""
    ut = _vector(u, "u", 3)
    vt = _vector(v, "v", 3)
    if ut.norm() < 1e-12:
        raise InputError("u must be a non-zero vector")
    ut = ut / ut.norm()
    vt = vt - (vt @ ut) * ut
    if vt.norm() < 1e-9:
        raise InputError("v must not be parallel to u")
    return ut, vt / vt.norm()


def plane_coordinates(points: TensorLike, origin: TensorLike, u: TensorLike, v: TensorLike) -> torch.Tensor:
    """Plane coordinates (..., 2) of points (..., 3): (a, b) = ((p - o)·u, (p - o)·v).

    Uses the same orthonormalization of (u, v) as ``plane_grid``, so it maps a
    grid's ``points`` back onto its ``coords``.
    """
    o = _vector(origin, "origin", 3)
    u, v = _orthonormal_pair(u, v)
    p = torch.as_tensor(points, dtype=_DTYPE)
    if p.shape[-1:] != (3,):
        raise InputError(f"points must have shape (..., 3), got {tuple(p.shape)}")
    d = p - o
    return torch.stack([d @ u, d @ v], dim=-1)


class EndEffectorState:
    """A policy's state from the kinematics: the end-effector position (3-D), or with ``frame`` =
    (origin, u, v) its ``plane_coordinates`` (2-D). A callable kin -> (B,d), as ``PolicyDynamics``
    takes it; named (not a closure) so that the one-call step (hierarchy/compiled_step.py) can read it."""

    def __init__(self, frame: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None) -> None:
        self.frame = frame

    def __call__(self, kin) -> torch.Tensor:
        p = kin.ee_position()
        if self.frame is None:
            return p
        return plane_coordinates(p, *self.frame)


def plane_grid(origin: TensorLike, u: TensorLike, v: TensorLike, extent_u: TensorLike, extent_v: TensorLike,
               counts: TensorLike) -> SurfaceGrid:
    """Centers evenly spread over a rectangle of a plane in 3-D.

    origin: (3,) a point of the plane; u, v: (3,) in-plane directions (u is
    normalized, v made orthogonal to u and normalized); extent_u, extent_v: a
    float e for the coordinate range (0, e) or a (lo, hi) pair; counts:
    (n_u, n_v). A center with plane coordinates (a, b) is origin + a·u + b·v.
    """
    o = _vector(origin, "origin", 3)
    uu, vv = _orthonormal_pair(u, v)
    n = _counts(counts, "counts", 2)
    (ua, ub), (va, vb) = _range(extent_u, "extent_u"), _range(extent_v, "extent_v")
    coords = _mesh([_linspace(ua, ub, n[0]), _linspace(va, vb, n[1])])
    points = o + coords[:, :1] * uu + coords[:, 1:] * vv
    return SurfaceGrid(points, coords, (n[0], n[1]))


def cylinder_grid(axis_point: TensorLike, axis_dir: TensorLike, radius: float, angle_range: TensorLike,
                  height_range: TensorLike, counts: TensorLike, ref_dir: TensorLike | None = None) -> SurfaceGrid:
    """Centers evenly spread over a patch of a cylinder surface.

    axis_point: (3,) a point on the axis (height 0); axis_dir: (3,) the axis
    direction; radius > 0; angle_range: (lo, hi) radians (a float a means
    (0, a)), measured from ``ref_dir`` (projected off the axis; default: a
    fixed direction perpendicular to the axis, see ``plane_basis``) towards
    axis × ref_dir; height_range: (lo, hi) along the axis (a float h means
    (0, h)); counts: (n_angle, n_height).

    A full turn (span of 2π) leaves out the endpoint so no two kernels coincide.
    ``coords`` holds (angle, height) per center.
    """
    c = _vector(axis_point, "axis_point", 3)
    a = _vector(axis_dir, "axis_dir", 3)
    if a.norm() < 1e-12:
        raise InputError("axis_dir must be a non-zero vector")
    a = a / a.norm()
    r = float(radius)
    if not r > 0:
        raise InputError(f"radius must be positive, got {radius}")
    if ref_dir is None:
        e1, _ = plane_basis(a)
    else:
        e1 = _vector(ref_dir, "ref_dir", 3)
        e1 = e1 - (e1 @ a) * a
        if e1.norm() < 1e-9:
            raise InputError("ref_dir must not be parallel to axis_dir")
        e1 = e1 / e1.norm()
    e2 = torch.linalg.cross(a, e1)
    n = _counts(counts, "counts", 2)
    (t0, t1), (h0, h1) = _range(angle_range, "angle_range"), _range(height_range, "height_range")
    if abs(abs(t1 - t0) - 2 * math.pi) < 1e-9 and n[0] > 1:
        angles = t0 + (t1 - t0) * torch.arange(n[0], dtype=_DTYPE) / n[0]
    else:
        angles = _linspace(t0, t1, n[0])
    coords = _mesh([angles, _linspace(h0, h1, n[1])])
    th, h = coords[:, :1], coords[:, 1:]
    points = c + h * a + r * (torch.cos(th) * e1 + torch.sin(th) * e2)
    return SurfaceGrid(points, coords, (n[0], n[1]))
