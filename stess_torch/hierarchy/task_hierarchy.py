"""TaskHierarchy: prioritized levels of tasks turned into joint velocities in one call.

One control step: one FK pass, every task's rows, the cascade of QPs, q̇.
Levels above the last one hold the safety tasks (joint limits, avoidance,
projections); a level whose rows cannot be met shows a non-zero slack, and
that is reported (``HierarchyStep.violations``), or raised with ``strict=True``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from ..errors import InputError, SafetyViolation
from ..tasks import Task, TaskRows
from .cascade import CascadeSolution, CascadeSolver
from .level import Level

if TYPE_CHECKING:
    from ..robot import Kinematics, Robot


@dataclass
class HierarchyStep:
    qdot: torch.Tensor                      # (B,n)
    kinematics: Kinematics                  # the Kinematics of this step's q
    rows: dict[str, TaskRows]               # per task name
    solution: CascadeSolution
    violations: dict[str, torch.Tensor] = field(default_factory=dict)  # task name -> (B,) max slack


def stack_level(tasks: list[Task], A: list[torch.Tensor], lower: list[torch.Tensor],
                upper: list[torch.Tensor]) -> Level:
    """One Level of the tasks' rows (J, bounds on J q̇), named after its tasks, so that a bad row's
    error says which task produced it. A level of one task (every level of the reach stacks)
    takes its rows as they are: no concatenation."""
    if len(A) == 1:
        return Level(A[0], lower[0], upper[0], name=tasks[0].name)
    return Level(torch.cat(A, 1), torch.cat(lower, 1), torch.cat(upper, 1), name="+".join(t.name for t in tasks))


def make_solver(solver: str | Mapping[str, Any] | CascadeSolver, damping: float = 1e-4) -> CascadeSolver:
    """A CascadeSolver from a backend name, a mapping ``{"backend": name, **options}``
    (the ``solver`` config group minus ``damping``), or a CascadeSolver (used as is)."""
    if isinstance(solver, CascadeSolver):
        return solver
    if isinstance(solver, str):
        return CascadeSolver(backend=solver, damping=damping)
    spec = dict(solver)
    return CascadeSolver(backend=spec.pop("backend", "proxsuite"), damping=damping, **spec)


class TaskHierarchy:
    """Levels of tasks, highest priority first, solved by a reusable ``CascadeSolver``
    (``solver``: anything ``make_solver`` takes).

    ``levels`` is a list whose entries are a Task or a list of Tasks (stacked on
    one level). ``safety_levels`` (default: all but the last) are the levels
    whose slacks are checked against ``slack_tol`` every step. The tolerance is
    not 0 because eq. 5 damps every level: a safety row that must push (a bound
    above 0) is met only up to a slack of about damping·bound/‖a‖², ~1e-5 here. Steps run without
    autograd unless ``differentiable``; with it, q̇ carries the gradient with respect
    to q and to any tensor the tasks use (a policy's parameters), through the
    cascade too (``differentiable.py``).
    """

    def __init__(self, robot: Robot, levels: Sequence[Task | Iterable[Task]],
                 solver: str | Mapping[str, Any] | CascadeSolver = "proxsuite", damping: float = 1e-4,
                 safety_levels: Iterable[int] | None = None, slack_tol: float = 1e-3, strict: bool = False,
                 differentiable: bool = False) -> None:
        self.robot = robot
        self.levels: list[list[Task]] = [[lvl] if isinstance(lvl, Task) else list(lvl) for lvl in levels]
        if not self.levels or any(not lvl for lvl in self.levels):
            raise InputError("TaskHierarchy needs at least one level and no empty level")
        names = [t.name for lvl in self.levels for t in lvl]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise InputError(f"TaskHierarchy: task names must be unique, repeated: {sorted(dup)}")
        self.solver = make_solver(solver, damping)
        n_levels = len(self.levels)
        self.safety_levels = set(range(n_levels - 1) if safety_levels is None else safety_levels)
        bad = [i for i in self.safety_levels if not 0 <= i < n_levels]
        if bad:
            raise InputError(f"TaskHierarchy.safety_levels {bad} out of range for {n_levels} levels")
        self.slack_tol = float(slack_tol)
        self.strict = strict
        self.differentiable = differentiable

    def task(self, name: str) -> Task:
        for lvl in self.levels:
            for t in lvl:
                if t.name == name:
                    return t
        raise KeyError(f"no task {name!r}; tasks: {[t.name for lvl in self.levels for t in lvl]}")

    def step(self, q: torch.Tensor, kin: Kinematics | None = None) -> HierarchyStep:
        """Joint velocities for configurations q (B,n) or (n,).

        kin: the batched ``robot.kinematics`` of exactly this q, computed elsewhere (say, for
        a clearance check after the simulator's step), so the step skips its own FK pass.
        """
        if self.differentiable:
            return self._step(q, kin)
        # A control step needs no autograd graph: skipping it saves a sixth of the step time.
        with torch.inference_mode():
            return self._step(q, kin)

    def _step(self, q: torch.Tensor, kin: Kinematics | None) -> HierarchyStep:
        unbatched = q.ndim == 1
        q2 = q.unsqueeze(0) if unbatched else q
        if kin is None:
            self._check_q(q2)   # named as the input, before an FK back-end reports it in its own words
            kin = self.robot.kinematics(q2)
        elif kin.q.shape != q2.shape or not torch.equal(kin.q, q2.to(kin.q)):
            raise InputError(f"TaskHierarchy.step: kin was computed at another q (kin.q of shape "
                             f"{tuple(kin.q.shape)}, q of shape {tuple(q.shape)}); pass the batched "
                             f"robot.kinematics of this very q, or none")
        rows: dict[str, TaskRows] = {}
        qp_levels, spans = [], []
        try:
            for lvl in self.levels:
                A, lo, hi, span, start = [], [], [], [], 0
                for t in lvl:
                    r, lower, upper = t.compute(kin)
                    rows[t.name] = r
                    A.append(r.J)
                    lo.append(lower)
                    hi.append(upper)
                    span.append((t.name, start, start + r.m))
                    start += r.m
                qp_levels.append(stack_level(lvl, A, lo, hi))
                spans.append(span)
            sol = self.solver.solve(qp_levels)
        except ValueError:
            # A NaN or inf in q reaches the levels as NaN rows: name the input, not the level it broke.
            self._check_q(q2)
            raise
        violations: dict[str, torch.Tensor] = {}
        for i in self.safety_levels:
            w = sol.slacks[i]
            if w.requires_grad or w.device.type != "cpu":
                slack = w.abs()
                for name, a, b in spans[i]:
                    worst = slack[:, a:b].max(dim=1).values
                    if (worst > self.slack_tol).any():
                        violations[name] = worst
                continue
            # The cascade's slacks are NumPy arrays seen as tensors: checked in NumPy (a few µs less a level).
            self._numpy_violations(i, w.numpy(), spans, violations)
        self._raise_if_strict(violations)
        qdot = sol.qdot[0] if unbatched else sol.qdot
        return HierarchyStep(qdot, kin, rows, sol, violations)

    def _numpy_violations(self, i: int, w: np.ndarray, spans: list, violations: dict[str, torch.Tensor]) -> None:
        slack = np.abs(w)
        slack = slack if slack.ndim == 2 else slack[None]
        for name, a, b in spans[i]:
            worst = np.maximum.reduce(slack[:, a:b], axis=1)
            if np.logical_or.reduce(worst > self.slack_tol):
                violations[name] = torch.from_numpy(worst)   # in the slacks' dtype

    def slack_violations(self, slacks: list[np.ndarray], spans: list) -> dict[str, torch.Tensor]:
        """``HierarchyStep.violations`` of float64 slacks (B,m_p) per level, ``spans[p]`` the (task, first
        row, end row) of level p; ``SafetyViolation`` with ``strict``: what ``step`` reports of its own."""
        violations: dict[str, torch.Tensor] = {}
        for i in self.safety_levels:
            self._numpy_violations(i, slacks[i], spans, violations)
        self._raise_if_strict(violations)
        return violations

    def _raise_if_strict(self, violations: dict[str, torch.Tensor]) -> None:
        if violations and self.strict:
            detail = ", ".join(f"{k}: {v.max().item():.3g}" for k, v in violations.items())
            raise SafetyViolation(f"safety tasks cannot be met (max slack) {detail}")

    @staticmethod
    def _check_q(q: torch.Tensor) -> None:
        bad = ~torch.isfinite(q.detach())
        if bad.any():
            b, j = (int(i) for i in bad.nonzero()[0])
            raise InputError(f"TaskHierarchy: input q has a non-finite entry {float(q[b, j])} at batch {b}, "
                             f"joint {j}; every joint angle must be a finite number")

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        return self.step(q).qdot
