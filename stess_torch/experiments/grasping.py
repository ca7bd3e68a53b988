"""The grasp after a roll-out (paper sec. III-B): close in, close the fingers, lift, judge.

The roll-out leaves the gripper on the outer cylinder of the grasp envelope.
Then, in the same PyBullet worlds:

1. approach: the outer cylinder is swapped for the inner one (ė* = −λe) while
   the tangent motion is held at zero, so the gripper moves straight in at the
   height and angle the policy chose;
2. close: both fingers (outside the hierarchy's chain) are driven explicitly,
   their target ramped down at the gripper's top speed;
3. lift: the envelope without its planes, and a constant upward velocity.

The grasp succeeded when the finger opening stays above a threshold (the
paper's empty-grasp test) and the object rose with the gripper.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from ..errors import InputError
from ..hierarchy.task_hierarchy import TaskHierarchy
from ..tasks import CylinderTangentCoordinates, PointCoordinates, PolicyDynamics, Task


def constant_velocity(values) -> PolicyDynamics:
    """A dynamics asking ė* = ``values`` (m,) on every row, whatever the state."""
    v = torch.as_tensor(values, dtype=torch.float64).reshape(1, -1)
    return PolicyDynamics(lambda x: v.to(x).expand(x.shape[0], -1), lambda kin: kin.q)


@dataclass
class GraspOutcome:
    """What the grasp phase of B roll-outs measured."""

    success: torch.Tensor        # (B,) bool
    opening: torch.Tensor        # (B,) finger joint value (m) at the end of the lift
    rise: torch.Tensor           # (B,) height gained by the object (m)
    inner_ee: torch.Tensor       # (B,3) gripper point after closing in
    min_clearance: torch.Tensor  # (B,) smallest arm–obstacle (table) distance during the phase (m)
    final_q: torch.Tensor        # (B,n)


class GraspPhase:
    """Runs approach, close and lift on a BulletSim whose worlds hold the roll-outs' final states.

    Args:
        setup: a ``GraspSetup`` (robot, safety tasks, envelope builder, object name).
        cfg: ``exp.grasp``: approach_s, close_s, lift_s, lift_speed (m/s),
            open/closed finger targets (m), success_opening (m), success_rise (m).
        dt: control period (s).
        solver, damping: the cascade's backend (a name or ``{"backend": name, **options}``) and λ.
    """

    def __init__(self, setup, cfg, dt: float, solver="proxsuite", damping: float = 1e-4):
        self.setup = setup
        self.dt = float(dt)
        for key in ("approach_s", "close_s", "lift_s", "lift_speed", "finger_speed", "success_opening", "success_rise"):
            if cfg.get(key) is None:
                raise InputError(f"exp.grasp.{key} is missing")
        self.n_approach = int(round(float(cfg.approach_s) / self.dt))
        self.n_close = int(round(float(cfg.close_s) / self.dt))
        self.n_lift = int(round(float(cfg.lift_s) / self.dt))
        self.finger_speed = float(cfg.finger_speed)
        self.success_opening = float(cfg.success_opening)
        self.success_rise = float(cfg.success_rise)
        inner = setup.inner
        axial = setup.axial
        hold = CylinderTangentCoordinates(inner, ref_dir=setup.ref_dir, axial=axial)
        self.approach = TaskHierarchy(setup.robot, [
            *setup.safety_tasks(),
            setup.envelope_tasks(inner, planes=True),
            Task("hold", hold, constant_velocity([0.0] * hold.dim)),
        ], solver=solver, damping=damping, safety_levels=(0, 1))
        around = CylinderTangentCoordinates(inner, ref_dir=setup.ref_dir, axial=False)
        self.lift = TaskHierarchy(setup.robot, [
            *setup.safety_tasks(),
            setup.envelope_tasks(inner, planes=False),
            [Task("hold", around, constant_velocity([0.0])),
             Task("lift", PointCoordinates([[0.0, 0.0, 1.0]]), constant_velocity([float(cfg.lift_speed)]))],
        ], solver=solver, damping=damping, safety_levels=(0, 1))

    @property
    def steps(self) -> int:
        return self.n_approach + self.n_close + self.n_lift

    def run(self, sim, q: torch.Tensor, on_step: Callable | None = None) -> GraspOutcome:
        """Grasp from the worlds' current state; q (B,n) the measured configurations.

        ``on_step(phase, t, q)`` is called after every control step (for pictures).
        """
        name = self.setup.object_name
        z0 = sim.object_positions()[name][:, 2].clone()
        min_clear = sim.min_clearance().clone()
        B, n = q.shape
        open_ = float(sim.gripper_opening().max())

        def advance(phase, t, qdot):
            nonlocal q, min_clear
            q = sim.step(qdot)
            min_clear = torch.minimum(min_clear, sim.min_clearance())
            if on_step is not None:
                on_step(phase, t, q)

        for t in range(self.n_approach):
            advance("approach", t, self.approach(q))
        inner_ee = self.setup.robot.kinematics(q).ee_position()
        still = torch.zeros(B, n, dtype=torch.float64)
        for t in range(self.n_close):
            # The gripper's top finger speed; the target goes to 0 so the fingers squeeze with their force limit.
            sim.set_gripper(max(0.0, open_ - self.finger_speed * self.dt * (t + 1)))
            advance("close", t, still)
        for t in range(self.n_lift):
            advance("lift", t, self.lift(q))
        opening = sim.gripper_opening()
        rise = sim.object_positions()[name][:, 2] - z0
        success = (opening > self.success_opening) & (rise > self.success_rise)
        return GraspOutcome(success, opening, rise, inner_ee, min_clear, q.clone())
