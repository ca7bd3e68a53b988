"""Batched roll-outs: policy → task dynamics → cascade → q̇ → simulator → next state.

One function, :func:`rollout`, serves every learner. The policy slot is driven
by a *command*, a callable x (B,d) -> ė* (B,D):

- :class:`ExploringCommand`: one policy evaluated at per-row parameters
  θ_b (+ PoWER's time-invariant noise), so the roll-outs of several trials and
  a trial's learning and evaluation roll-outs advance together;
- :class:`ModuleCommand`: each trial's own policy module on its rows, so that
  gradients reach its parameters (``differentiable=True``).

Both replace a non-finite output row by 0, and the roll-out then stops that row
(``nan_step``); the exploring one also logs each step's active parameter group
(PoWER's per-kernel credit; a batch without it reports group 0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any, Protocol, Self

import numpy as np
import torch

from ..errors import InputError
from ..hierarchy.compiled_step import CompiledStep, plan_step
from ..policies.rbf import RBFPolicy
from ..tasks import PolicyDynamics

if TYPE_CHECKING:   # annotations only: the robot module needs none of these
    from ..hierarchy.task_hierarchy import TaskHierarchy
    from ..robot import Kinematics, Robot

__all__ = ["RolloutBatch", "RolloutSetup", "ExploringCommand", "ModuleCommand", "rollout", "slot_dynamics"]


class RolloutSetup(Protocol):
    """What a roll-out reads of an experiment's setup (``ReachSetup``, ``GraspSetup``, ...)."""

    @property
    def robot(self) -> Robot: ...
    @property
    def q0(self) -> torch.Tensor: ...   # (n,) start configuration
    @property
    def hierarchy(self) -> TaskHierarchy: ...
    @property
    def policy_slot(self) -> PolicyDynamics: ...


def slot_dynamics(hierarchy: TaskHierarchy, name: str) -> PolicyDynamics:
    """The dynamics of task ``name``, the policy slot a roll-out drives; an InputError if it is not one."""
    dynamics = hierarchy.task(name).dynamics
    if not isinstance(dynamics, PolicyDynamics):
        raise InputError(f"task {name!r} is the policy slot, but its dynamics is a {type(dynamics).__name__}, "
                         "not a PolicyDynamics")
    return dynamics


@dataclass
class RolloutBatch:
    q: torch.Tensor               # (B,T,n) configuration at the start of each control step
    ee: torch.Tensor              # (B,T,3) end-effector position at the start of each step
    qdot: torch.Tensor            # (B,T,n) commanded joint velocities (with graph when differentiable)
    active: torch.Tensor          # (B,T) most active parameter group (RBF kernel) per step
    final_q: torch.Tensor         # (B,n) after the last step
    final_ee: torch.Tensor        # (B,3) (with graph when differentiable)
    collided: torch.Tensor        # (B,) bool: the simulator saw contact
    collision_step: torch.Tensor  # (B,) long, -1 without collision
    min_clearance: torch.Tensor   # (B,) smallest robot–obstacle signed distance (m)
    safety_slack: torch.Tensor    # (B,) largest slack of a safety level (0: every safety task met)
    nan_step: torch.Tensor | None = None  # (B,) long: first step with a non-finite policy output, -1 without
    replay_error: float = 0.0     # differentiable: largest |q̇ replay − numeric| (hierarchy/differentiable.py)
    self_contacts: torch.Tensor | None = None   # (B,) long: steps with a self-contact; None: the sim does not count

    def detached_cpu(self) -> Self:
        """A copy whose tensors are detached and on the CPU (what the runner records and logs)."""
        changes: dict[str, Any] = {}   # field name -> value: replace() takes each field's own type
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, torch.Tensor):
                changes[f.name] = value.detach().cpu()
        return replace(self, **changes)


class _Command:
    """A policy-slot callable that logs each step's active groups and non-finite rows."""

    def __init__(self, guard: bool = True):
        self.active: list[torch.Tensor] = []
        self.bad: list[torch.Tensor] | None = [] if guard else None

    def _output(self, y: torch.Tensor, active: torch.Tensor | None) -> torch.Tensor:
        if active is not None:
            self.active.append(active)
        if self.bad is not None:
            if y.device.type == "cpu" and not y.requires_grad and y.dtype in (torch.float64, torch.float32):
                # the same test in NumPy: one call instead of a handful of tiny torch ops a step
                finite = np.isfinite(y.numpy()).all(axis=1)
                bad = torch.from_numpy(~finite)
                any_bad = not finite.all()
            else:
                bad = ~torch.isfinite(y).all(dim=1)
                any_bad = bool(bad.any())
            self.bad.append(bad)
            if any_bad:   # 0 keeps the cascade solvable; the roll-out stops the row
                y = y.masked_fill(bad.unsqueeze(1), 0.0)
        return y

    def record(self, active: torch.Tensor, bad: np.ndarray) -> None:
        """What ``_output`` logs, for a step that evaluated the policy in C++ (its non-finite rows already 0)."""
        self.active.append(active)
        if self.bad is not None:
            self.bad.append(torch.from_numpy(bad))
        elif bad.any():
            _refuse_non_finite()


class ExploringCommand(_Command):
    """π(x; θ_b + ε_b,t) per row b: ``policy.explore`` with base (B,P) and noise (B,P) or None."""

    def __init__(self, policy, base: torch.Tensor, noise: torch.Tensor | None, guard: bool = True):
        super().__init__(guard)
        self.policy, self.base, self.noise = policy, base, noise

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        y, active = self.policy.explore(x, self.base, self.noise)
        return self._output(y, active)


class ModuleCommand(_Command):
    """Rows [i·k, (i+1)·k) go to ``policies[i]`` itself (gradients reach its parameters).

    With ``context`` (B,c) the policy input is [x, context] (a context-conditioned policy).
    """

    def __init__(self, policies: Sequence, rows_per_policy: int = 1, context: torch.Tensor | None = None,
                 guard: bool = True):
        super().__init__(guard)
        self.policies, self.k, self.context = list(policies), int(rows_per_policy), context

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        inp = x if self.context is None else torch.cat([x, self.context.to(x)], dim=1)
        k = self.k
        y = torch.cat([p(inp[i * k:(i + 1) * k]) for i, p in enumerate(self.policies)], dim=0)
        return self._output(y, None)   # no per-kernel credit for a gradient: skip the active groups


def _refuse_non_finite() -> None:
    raise InputError("PolicyDynamics: the policy returned NaN/inf; refusing to command the arm with it")


def _one_call(h: TaskHierarchy, slot: PolicyDynamics, command) -> CompiledStep | None:
    """The roll-out's step as one C++ call where ``solver.one_call`` and the stack allow it (compiled_step.py)."""
    if getattr(h.solver, "one_call", "auto") is False:
        return None
    if isinstance(command, ExploringCommand):
        return plan_step(h, slot, command.policy, command.base, command.noise, command.record)
    if isinstance(command, RBFPolicy):   # the policy itself, without exploration or logs
        def check(active: torch.Tensor, bad: np.ndarray) -> None:
            if bad.any():
                _refuse_non_finite()

        return plan_step(h, slot, command, command.weights, None, check)
    return plan_step(h, slot, why_not=f"the policy slot's command is a {type(command).__name__}")


def _clearance(sim, kin: Kinematics | None, differentiable: bool) -> torch.Tensor:
    """(B,) smallest clearance at the simulator's current q, whose FK ``kin`` the hierarchy computed."""
    if differentiable:   # from the step's own FK, outside the graph (KinematicSim does no FK of its own then)
        if kin is None:
            raise InputError("rollout(differentiable=True): the clearance needs the step's kinematics, got none")
        with torch.no_grad():
            per = list(sim.clearances_of(kin.sphere_centers().detach()).values())
        return torch.stack(per).min(0).values if per else torch.full((kin.q.shape[0],), float("inf"),
                                                                      dtype=torch.float64)
    adopt = getattr(sim, "adopt_kinematics", None)   # KinematicSim: reuse the hierarchy's FK
    if adopt is not None and kin is not None:
        adopt(kin)
    return sim.min_clearance()


def rollout(setup: RolloutSetup, sim, command, steps: int, q0: torch.Tensor | None = None, batch: int | None = None,
            differentiable: bool = False) -> RolloutBatch:
    """Run ``steps`` control steps of B roll-outs of ``command`` in the policy slot of ``setup``.

    command: an :class:`ExploringCommand`, a :class:`ModuleCommand` or any callable
    x (B,d) -> (B,D). q0 (B,n) defaults to ``setup.q0`` repeated ``batch`` times
    (``batch`` defaults to the rows of ``command.base``). An element whose arm
    touches an obstacle stops there (q̇ = 0 from the next step on); one whose
    policy output is not finite stops at once (``nan_step`` records when).

    ``differentiable``: the hierarchy runs with gradients and the result's
    ``qdot`` and ``final_ee`` carry the graph (``sim`` must be a
    ``KinematicSim(differentiable=True)``).

    The cascade's warm starts are dropped first, so that a roll-out's result
    depends only on its own inputs: a resumed run repeats an uninterrupted one exactly.
    """
    robot, h = setup.robot, setup.hierarchy
    n = robot.n_dof
    if differentiable and not getattr(sim, "differentiable", False):
        raise InputError("rollout(differentiable=True) needs KinematicSim(..., differentiable=True)")
    if q0 is None:
        if batch is None:   # as many rows as the command's parameters
            base = getattr(command, "base", None)
            if not isinstance(base, torch.Tensor):
                raise InputError("rollout: give q0 or batch; the command has no base (B,P) to count the rows of")
            batch = base.shape[0]
        q0 = setup.q0.expand(batch, n).clone()
    B = q0.shape[0]
    was = h.differentiable
    h.differentiable = differentiable
    setup.policy_slot.set_policy(command)
    try:
        h.solver.reset()
        # solver.one_call: the whole step in one C++ call where the stack allows it (compiled_step.py)
        plan = None if differentiable else _one_call(h, setup.policy_slot, command)
        step_at = h.step if plan is None else plan.step
        q = sim.reset(q0)
        dev = q.device
        bad = getattr(command, "bad", None)
        qs, ees, qdots = [], [], []
        collided = torch.zeros(B, dtype=torch.bool, device=dev)
        stopped = torch.zeros(B, dtype=torch.bool, device=dev)   # collided or NaN: q̇ = 0
        collision_step = torch.full((B,), -1, dtype=torch.long, device=dev)
        nan_step = torch.full((B,), -1, dtype=torch.long, device=dev)
        slack = torch.zeros(B, dtype=torch.float64, device=dev)
        # self-contacts only where the simulator was asked to look (sim.self_collision=true)
        self_hits = torch.zeros(B, dtype=torch.long, device=dev) if getattr(sim, "self_collision", False) else None
        replay_error = 0.0
        # The hierarchy's step at q_t comes before q_t's collision check, so that the
        # clearance can reuse that step's FK.
        step = step_at(q)
        min_clear = _clearance(sim, step.kinematics, differentiable).clone()
        kin: Kinematics | None = None   # the FK at the q after each step, where the roll-out needs it
        for t in range(steps):
            if bad and bool(bad[-1].any()):   # the policy's output in ``step``
                new = bad[-1].to(dev) & (nan_step < 0)
                nan_step[new] = t
                stopped = stopped | new   # out of place: masked_fill keeps the mask for backward
            # Book-keeping on the simulator's device (PyBullet: CPU; KinematicSim: the robot's).
            qdot = step.qdot.to(dev).masked_fill(stopped.unsqueeze(1), 0.0)
            qs.append(q.detach())
            ees.append(step.kinematics.ee_position().detach().to(dev))
            qdots.append(qdot)
            for worst in step.violations.values():
                slack = torch.maximum(slack, worst.detach().to(dev))
            if differentiable:
                replay_error = max(replay_error, step.solution.replay_error or 0.0)
            q = sim.step(qdot)
            if self_hits is not None:
                self_hits += (sim.self_contacts().to(dev) > 0).long()
            kin = None
            if t + 1 < steps:
                step = step_at(q)
                kin = step.kinematics
            elif differentiable:
                kin = robot.kinematics(q)
            clear = _clearance(sim, kin, differentiable)
            min_clear = torch.minimum(min_clear, clear)
            hit = (clear < 0) & ~collided
            collision_step[hit] = t
            collided |= hit
            stopped = stopped | hit
        if not differentiable:
            kin = robot.kinematics(q)
        elif kin is None:   # the last step's FK, above; absent only when no step ran
            raise InputError(f"rollout(differentiable=True) needs steps >= 1, got {steps}")
        final_ee = kin.ee_position().to(dev)
    finally:
        h.differentiable = was
    log = getattr(command, "active", None)
    active = torch.stack(log, 1) if log else torch.zeros(B, steps, dtype=torch.long)
    return RolloutBatch(torch.stack(qs, 1), torch.stack(ees, 1), torch.stack(qdots, 1), active,
                        q.detach().clone(), final_ee, collided, collision_step, min_clear, slack, nan_step,
                        replay_error, self_hits)
