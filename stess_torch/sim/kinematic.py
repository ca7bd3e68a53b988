"""KinematicSim: the robot moves exactly as commanded, B roll-outs at once.

q <- q + q̇·dt, in torch, batched. Collisions are those of the robot's
collision spheres against the scene primitives:
clearance(s, o) = o.signed_distance(center_s) - radius_s. With a URDF whose
collision geometry is these very spheres (the YuMi arm) this agrees with
:class:`~stess_torch.sim.bullet.BulletSim` to PyBullet's accuracy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from stess_torch.geometry import quaternion_to_matrix
from stess_torch.sim import Simulator
from stess_torch.sim.scene import Scene

if TYPE_CHECKING:   # annotations only: the robot module needs none of these
    from stess_torch.policies.base import TensorLike
    from stess_torch.robot import Kinematics, Robot
    from stess_torch.tasks.self_collision import SelfClearance


class KinematicSim(Simulator):
    """Batched ideal velocity integrator with sphere-based collision checks.

    Args:
        robot: ``Robot`` providing ``kinematics(q).sphere_centers()`` and
            ``collision_spheres``.
        scene: obstacles and robot base pose (the base pose moves the spheres).
        dt: control period (s).
        on_limit, limit_tolerance: see :class:`~stess_torch.sim.Simulator`;
            q is never clamped, so a limit violation is raised by default.
        differentiable: keep the autograd graph through the integration (off by
            default: a policy's output would otherwise chain every step of a
            roll-out into one graph).
    """

    name = "kinematic"

    def __init__(self, robot: Robot, scene: Scene, dt: float = 0.01, on_limit: str = "raise",
                 limit_tolerance: float = 1e-6, differentiable: bool = False, self_collision: bool = False) -> None:
        super().__init__(robot, scene, dt=dt, on_limit=on_limit, limit_tolerance=limit_tolerance)
        self.differentiable = bool(differentiable)
        self.self_collision = bool(self_collision)   # roll-outs count self_contacts() (sphere pairs)
        ref = torch.as_tensor(robot.q_lower)
        # The robot's FK device (its chain), which may differ from where its limit tensors live.
        self._device, self._dtype = torch.device(getattr(robot, "device", ref.device)), ref.dtype
        spheres = list(robot.collision_spheres)
        self._radii = torch.tensor([float(s.radius) for s in spheres], dtype=self._dtype, device=self._device)
        self._base_R = quaternion_to_matrix(scene.base_orientation).to(self._device, self._dtype)
        self._base_p = torch.tensor(scene.base_position, dtype=self._dtype, device=self._device)
        self._identity_base = scene.has_identity_base
        self._obstacles = {name: prim.to(self._device, self._dtype) for name, prim in scene.obstacles.items()}
        self._centers: torch.Tensor | None = None  # sphere centers of the current q, computed on demand
        self._self: SelfClearance | None = None     # the self-collision pairs, built on first self_contacts()
        self.reset(torch.as_tensor(robot.q_home, dtype=torch.float64))

    def _prepare(self, x: torch.Tensor) -> torch.Tensor:
        x = x.to(self._device, self._dtype)
        return x if self.differentiable else x.detach()

    def reset(self, q0: TensorLike) -> torch.Tensor:
        """Start B roll-outs at q0 (B,n) (or (n,): B = 1). Returns q (B,n)."""
        q, _ = self._batched(q0, "q0", None)
        excess = self._check_limits(q, "reset")
        self.batch_size = q.shape[0]
        self.limit_excess = excess
        self._q = self._prepare(q).clone()
        self._centers = None
        return self.q

    def step(self, qdot: TensorLike) -> torch.Tensor:
        """q <- q + qdot·dt for qdot (B,n) (or (n,) when B = 1); returns q in qdot's rank."""
        qd, unbatched = self._batched(qdot, "qdot", self.batch_size)
        q_new = self._q + self._prepare(qd) * self.dt
        # Checked before committing, so a raised violation leaves the last valid state.
        excess = self._check_limits(q_new, "step")
        self.limit_excess = torch.maximum(self.limit_excess, excess)
        self._q = q_new
        self._centers = None
        return self._q[0] if unbatched else self._q

    @property
    def q(self) -> torch.Tensor:
        return self._q

    def adopt_kinematics(self, kin: Kinematics) -> bool:
        """Take the sphere centres from ``kin``, a Kinematics computed elsewhere at the current q.

        A roll-out's hierarchy runs FK at every q the simulator reaches; reusing
        it saves a second FK pass per control step. Ignored (returns False)
        unless ``kin.q`` is exactly the current q, or when differentiable.
        """
        if self.differentiable or self._centers is not None:
            return False
        kq = kin.q
        if kq.shape != self._q.shape or kq.device != self._q.device or not torch.equal(kq.to(self._dtype), self._q):
            return False
        c = kin.sphere_centers().to(self._dtype)
        if not self._identity_base:
            c = c @ self._base_R.T + self._base_p
        self._centers = c
        return True

    def sphere_centers(self) -> torch.Tensor:
        """(B,S,3) world positions of the robot's collision spheres at the current q."""
        if self._centers is None:
            c = self.robot.kinematics(self._q).sphere_centers()
            if not self._identity_base:
                c = c @ self._base_R.T + self._base_p
            self._centers = c
        return self._centers

    def clearances(self) -> dict[str, torch.Tensor]:
        """Obstacle name -> (B,) min over spheres of signed distance minus sphere radius (m)."""
        if self._radii.numel() == 0:
            inf = torch.full((self.batch_size,), float("inf"), dtype=self._dtype, device=self._device)
            return {name: inf for name in self._obstacles}
        return self.clearances_of(self.sphere_centers(), base_frame=False)

    def clearances_of(self, centers: torch.Tensor, base_frame: bool = True) -> dict[str, torch.Tensor]:
        """Like ``clearances`` for sphere centers (B,S,3) computed elsewhere (e.g. a hierarchy step's FK).

        ``base_frame``: the centers are in the robot's base frame (as ``Kinematics.sphere_centers``
        gives them) and are moved by the scene's base pose first.
        """
        c = centers
        if base_frame and not self._identity_base:
            c = c @ self._base_R.T + self._base_p
        return {name: (prim.signed_distance(c) - self._radii).min(dim=1).values
                for name, prim in self._obstacles.items()}

    def self_contacts(self) -> torch.Tensor:
        """(B,) sphere pairs that can meet (``self_collision_pairs``) overlapping (``SelfClearance.contacts``)."""
        if self._self is None:
            from ..tasks.self_collision import SelfClearance  # lazily: the tasks need no simulator
            self._self = SelfClearance.for_robot(self.robot)
        return self._self.contacts(self.robot.kinematics(self._q).sphere_centers())

    def min_clearance(self) -> torch.Tensor:
        """(B,) smallest sphere clearance over all obstacles; +inf without obstacles."""
        per = list(self.clearances().values())
        if not per:
            return torch.full((self.batch_size,), float("inf"), dtype=self._dtype, device=self._device)
        return torch.stack(per).min(dim=0).values
