"""Simulators: what happens to the commanded joint velocities.

Two implementations share the :class:`Simulator` interface:

- :class:`BulletSim` (``"bullet"``): PyBullet, velocity-controlled joints under
  gravity, clearances from PyBullet's own collision geometry;
- :class:`KinematicSim` (``"kinematic"``): batched torch integration
  q <- q + q̇·dt, clearances of the robot's collision spheres against the scene
  primitives.

Both take ``reset(q0 (B,n))``, ``step(qdot (B,n)) -> q (B,n)`` and report
``min_clearance() -> (B,)`` (signed, metres, negative when penetrating) and
``in_collision() -> (B,)``. Neither clamps q to the joint limits: keeping them
is the hierarchy's job, so leaving them is recorded (``limit_excess``) or
raised (:class:`JointLimitError`), never hidden.
"""

from __future__ import annotations

import inspect
import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, Self

import torch

from stess_torch.errors import InputError, JointLimitError
from stess_torch.sim.scene import Scene

if TYPE_CHECKING:   # annotations only
    from stess_torch.policies.base import TensorLike
    from stess_torch.robot import Robot


class Simulator(ABC):
    """Common interface and input checks of the simulators.

    Args (of every subclass):
        robot: a ``stess_torch.robot.Robot`` (or anything with the same attributes).
        scene: the :class:`Scene` to simulate; its robot must be ``robot``.
        dt: control period (s): one :meth:`step` advances time by dt.
        on_limit: "raise" (raise :class:`JointLimitError`) or "record" (only
            update :attr:`limit_excess`) when q leaves the limits by more than
            ``limit_tolerance``.
    """

    name: str = "?"

    def __init__(self, robot: Robot, scene: Scene, dt: float = 0.01, on_limit: str = "raise",
                 limit_tolerance: float = 1e-6) -> None:
        if not isinstance(scene, Scene):
            raise InputError(f"scene must be a stess_torch.sim.Scene, got {type(scene).__name__}")
        scene.check_robot(robot)
        try:
            seconds = math.nan if isinstance(dt, (bool, str)) else float(dt)
        except (TypeError, ValueError):
            seconds = math.nan
        if not 0 < seconds < math.inf:
            raise InputError(f"dt must be a positive, finite number of seconds, got {dt!r}")
        if on_limit not in ("raise", "record"):
            raise InputError(f"on_limit must be 'raise' or 'record', got {on_limit!r}")
        self.robot = robot
        self.scene = scene
        self.dt = float(dt)
        self.on_limit = on_limit
        self.limit_tolerance = float(limit_tolerance)
        self.joint_names = list(robot.joint_names)
        self.n_dof = len(self.joint_names)
        self._q_lower = torch.as_tensor(robot.q_lower, dtype=torch.float64).cpu()
        self._q_upper = torch.as_tensor(robot.q_upper, dtype=torch.float64).cpu()
        self.batch_size = 1
        self.limit_excess = torch.zeros(1, dtype=torch.float64)

    # --- the interface -------------------------------------------------
    @abstractmethod
    def reset(self, q0: TensorLike) -> torch.Tensor:
        """Put the robot at q0 (B,n) (or (n,)) at rest; B sets the batch size. Returns q."""

    @abstractmethod
    def step(self, qdot: TensorLike) -> torch.Tensor:
        """Apply joint velocities qdot (B,n) (or (n,) when B = 1) for dt; returns the new q, same rank."""

    @property
    @abstractmethod
    def q(self) -> torch.Tensor:
        """Current joint positions (B,n), float64."""

    @abstractmethod
    def clearances(self) -> dict[str, torch.Tensor]:
        """Obstacle name -> (B,) signed distance (m) between the robot and that obstacle."""

    def min_clearance(self) -> torch.Tensor:
        """(B,) smallest signed distance (m) between the robot and any obstacle; +inf without obstacles."""
        per = list(self.clearances().values())
        if not per:
            return torch.full((self.batch_size,), float("inf"), dtype=torch.float64)
        return torch.stack(per).min(dim=0).values

    def in_collision(self) -> torch.Tensor:
        """(B,) bool: the robot touches or penetrates an obstacle (min_clearance < 0)."""
        return self.min_clearance() < 0

    def close(self) -> None:  # noqa: B027 - a no-op default on purpose: only BulletSim holds anything
        """Release what the simulator holds (physics clients); idempotent."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- shared checks ---------------------------------------------------
    def _batched(self, x: TensorLike, name: str, batch: int | None) -> tuple[torch.Tensor, bool]:
        """x as a (B,n) float64 tensor (B = ``batch`` if given), and whether it came unbatched."""
        t = torch.as_tensor(x, dtype=torch.float64)
        shape = tuple(t.shape)
        n = self.n_dof
        if batch is None:
            want = f"(B, {n}) or ({n},)"
        else:
            want = f"({batch}, {n})" + (f" or ({n},)" if batch == 1 else " (the batch size set by reset)")
        unbatched = t.dim() == 1
        if unbatched and (batch is None or batch == 1):
            t = t.unsqueeze(0)
        if t.dim() != 2 or t.shape[1] != n or (batch is not None and t.shape[0] != batch) or t.shape[0] == 0:
            raise InputError(f"{name} must have shape {want} (n = {n} joints), got {shape}")
        bad = ~torch.isfinite(t).all(dim=1)
        if bad.any():
            b = int(bad.nonzero()[0])
            raise InputError(f"{name} must be finite; batch element {b} is {t[b].tolist()}")
        return t, unbatched

    def _check_limits(self, q: torch.Tensor, what: str) -> torch.Tensor:
        """Excess (B,) of q (B,n) over the joint limits; raises when on_limit == 'raise'."""
        qc = q.detach().cpu()
        over = torch.maximum(qc - self._q_upper, self._q_lower - qc).clamp_min(0)
        excess = over.max(dim=1).values
        if self.on_limit == "raise" and (excess > self.limit_tolerance).any():
            b = int(excess.argmax())
            j = int(over[b].argmax())
            raise JointLimitError(
                f"{what}: joint {self.joint_names[j]!r} of batch element {b} at {float(qc[b, j]):.6g} is outside "
                f"[{float(self._q_lower[j]):.6g}, {float(self._q_upper[j]):.6g}] by {float(over[b, j]):.3g} "
                f"(tolerance {self.limit_tolerance:g})"
            )
        return excess


def make_sim(name: str, robot: Robot, scene: Scene, **kwargs: Any) -> Simulator:
    """Build a simulator by name: "bullet" (:class:`BulletSim`) or "kinematic" (:class:`KinematicSim`)."""
    sims: dict[str, type[Simulator]] = {"bullet": BulletSim, "kinematic": KinematicSim}
    if name not in sims:
        raise InputError(f"unknown simulator {name!r}; choose one of {sorted(sims)}")
    # An unknown option (a typo in +sim.KEY=VALUE) is named here, not left to a TypeError.
    params = inspect.signature(sims[name].__init__).parameters
    options = [p for p in params if p not in ("self", "robot", "scene")]
    unknown = sorted(set(kwargs) - set(options))
    if unknown:
        raise InputError(f"simulator {name!r}: unknown option(s) {unknown}; its options are {options}")
    return sims[name](robot, scene, **kwargs)


# Imported last: both modules subclass Simulator defined above.
from stess_torch.sim.bullet import BulletSim  # noqa: E402
from stess_torch.sim.kinematic import KinematicSim  # noqa: E402

__all__ = ["Scene", "Simulator", "JointLimitError", "BulletSim", "KinematicSim", "make_sim"]
