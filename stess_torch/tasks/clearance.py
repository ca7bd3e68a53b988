"""Clearance tasks: the robot's collision spheres kept off obstacles, and a point kept outside a sphere."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
import torch

from .._constants import derived
from ..errors import InputError
from ..geometry import Box, Cylinder, Plane, Sphere
from ..robot.kinematics import rows_extension
from .base import INF, TaskDefinition, Vector, _interval, _PointTask
from .rows import TaskRows

if TYPE_CHECKING:   # annotations only: the robot module needs none of these
    from ..robot import Kinematics, Robot

Obstacle = Box | Sphere | Plane | Cylinder


class PointOutsideSphere(_PointTask):
    """Point outside a sphere with a margin: e = ‖p − c‖ − R ≥ margin."""

    dim = 1

    def __init__(self, sphere: Sphere, margin: float = 0.0, link: str | None = None,
                 point: Vector | None = None) -> None:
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

    def __init__(self, obstacles: Mapping[str, Obstacle] | Sequence[Obstacle], radii: Vector, margin: float = 0.0,
                 n_closest: int | None = None) -> None:
        self.obstacles = list(obstacles.values()) if isinstance(obstacles, Mapping) else list(obstacles)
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
    def for_robot(cls, robot: Robot, obstacles: Mapping[str, Obstacle] | Sequence[Obstacle], margin: float = 0.0,
                  n_closest: int | None = None) -> SphereClearance:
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
