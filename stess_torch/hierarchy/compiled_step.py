"""The whole control step in one C++ call (``solver.one_call``), planned from the Python task objects.

A step of the standard stacks is ~50 Python-level calls on the fastest torch path: the FK, each task's
rows, the policy (an ``nn.Module``), ``Level``'s checks, the cascade. :func:`plan_step` reads a
``TaskHierarchy`` and the policy slot's RBF policy once, and where every piece is one of the library's
own kinds it returns a :class:`CompiledStep`, whose ``step(q)`` is one call of
``_cascade.Cascade.step`` (backends/_step.h + _cascade.cpp): per batch element the C++ chain's FK
(_chain.h), the rows and bounds of every level (the C++ rows of _rows.h and the dynamics of
tasks/dynamics.py), the RBF evaluation with its exploration noise (``RBFPolicy.explore``), then the
cascade on the compiled ProxSuite loop's own state (its warm starts, counters, threads and the Python
re-solve of what it flags). Equal to the torch path to rounding (~1e-12), not bit for bit.

The pieces it knows: ``JointPositions`` with ``JointLimitDynamics``; ``SphereClearance``,
``PointOnPlane`` and ``PointPosition`` with ``FirstOrder``; ``PointCoordinates`` with the
``PolicyDynamics`` slot whose state is an ``EndEffectorState`` and whose policy is an ``RBFPolicy``
with fixed kernels (weights only) in float64; on a CPU float64 robot, without gradients, with the
compiled ProxSuite cascade (``+solver.compiled=true``). Anything else (a user's task, a self-clearance
level, a learned kernel width, a GPU, float32, a differentiable roll-out) is the torch path: the plan
says why (a debug log), and ``solver.one_call=true`` turns that reason into an ``InputError``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from ..errors import InputError
from ..policies.kernels import EndEffectorState, _orthonormal_pair
from ..policies.rbf import RBFPolicy
from ..robot.kinematics.compiled_kinematics import CompiledKinematics
from ..tasks import Task
from ..tasks.clearance import SphereClearance
from ..tasks.dynamics import FirstOrder, JointLimitDynamics, PolicyDynamics, VelocityBounds
from ..tasks.joints import JointPositions
from ..tasks.point import PointCoordinates, PointOnPlane, PointPosition
from .backends.proxsuite_backend import ProxsuiteBackend
from .cascade import CascadeSolution
from .task_hierarchy import HierarchyStep, TaskHierarchy

__all__ = ["CompiledStep", "plan_step"]

log = logging.getLogger(__name__)

#: What the plan reports of the policy's output each step: (active kernel (B,), non-finite rows (B,) bool).
PolicyLog = Callable[[torch.Tensor, np.ndarray], None]


class _Unsupported(InputError):
    """A piece the one-call step does not know: the message names it (raised as such with one_call=true)."""


def _np(t: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float64).reshape(-1)


def _point(definition: Any, tables: Any) -> dict[str, Any]:
    """The frame and local coordinates of a point task's point (``link=None``: the end effector's)."""
    if definition.link is None:
        return {"frame": tables.ee_frame, "local": tables.tcp_np.reshape(3)}
    local = np.zeros(3) if definition.point is None else _np(definition.point)
    return {"frame": tables.frame(definition.link), "local": local}


def _task(t: Task, tables: Any, n: int) -> dict[str, Any]:
    """One task as _step.h's dict; ``_Unsupported`` naming it otherwise."""
    d, dyn = t.definition, t.dynamics
    out: dict[str, Any] = {"name": t.name}
    if type(d) is JointPositions and type(dyn) is JointLimitDynamics and type(dyn.position) is FirstOrder \
            and type(dyn.velocity) is VelocityBounds and d.dim == n:
        return {**out, "kind": 0, "gain": dyn.position.gain, "q_lower": _np(d.q_lower), "q_upper": _np(d.q_upper),
                "velocity_limit": _np(dyn.velocity.limit)}
    if type(d) is SphereClearance and type(dyn) is FirstOrder:
        kinds, params, radii = d._obstacle_arrays()
        if len(radii) != len(tables.sphere_frames_np):
            raise _Unsupported(f"task {t.name!r}: {len(radii)} radii for {len(tables.sphere_frames_np)} spheres")
        return {**out, "kind": 1, "gain": dyn.gain, "sphere_frame": tables.sphere_frames_np,
                "sphere_local": tables.sphere_local3_np.reshape(-1), "radii": radii, "kinds": kinds,
                "params": params.reshape(-1), "n_closest": d.n_closest or 0, "margin": d.margin}
    if type(d) is PointCoordinates and type(dyn) is PolicyDynamics:
        return {**out, "kind": 2, "directions": _np(d.directions), **_point(d, tables)}
    if type(d) is PointOnPlane and type(dyn) is FirstOrder:
        lo, hi = PointOnPlane._SIDES[d.side]
        lo = lo + d.margin if d.side == "above" else lo   # as PointOnPlane.compute
        hi = hi - d.margin if d.side == "below" else hi
        return {**out, "kind": 3, "gain": dyn.gain, "normal": _np(d.plane.normal), "offset": float(d.plane.offset),
                "lower": lo, "upper": hi, **_point(d, tables)}
    if type(d) is PointPosition and type(dyn) is FirstOrder:
        return {**out, "kind": 4, "gain": dyn.gain, "target": _np(d.target), **_point(d, tables)}
    raise _Unsupported(f"task {t.name!r}: {type(d).__name__} with {type(dyn).__name__}")


def _policy(slot: Task, policy: Any) -> dict[str, Any]:
    """The slot's RBF policy and state as _step.h's dict; ``_Unsupported`` naming what does not fit."""
    dyn, definition = slot.dynamics, slot.definition
    assert isinstance(dyn, PolicyDynamics) and isinstance(definition, PointCoordinates)   # _plan picked it so
    state = dyn.state_fn
    if type(state) is not EndEffectorState or definition.link is not None:
        raise _Unsupported(f"task {slot.name!r}: the policy's state is not the end effector's (EndEffectorState)")
    if type(policy) is not RBFPolicy or len(policy._parameters) != 1:
        raise _Unsupported(f"task {slot.name!r}: the policy is not an RBFPolicy with fixed kernels "
                           f"({type(policy).__name__})")
    if policy.dtype != torch.float64 or policy.device.type != "cpu":
        raise _Unsupported(f"task {slot.name!r}: the policy is {policy.dtype} on {policy.device}")
    out: dict[str, Any] = {"state": 0}
    if state.frame is not None:
        origin, u, v = state.frame
        u, v = _orthonormal_pair(u, v)   # as plane_coordinates does at every call
        out = {"state": 1, "origin": _np(origin), "u": _np(u), "v": _np(v)}
    N, D = policy.weights.shape
    if D != definition.dim or policy.in_dim != (3 if state.frame is None else 2):
        raise _Unsupported(f"task {slot.name!r}: the policy's sizes do not fit the slot")
    with torch.no_grad():
        inv = policy._inv_two_sigma_sq(policy.log_sigma)
    return {**out, "N": N, "d": policy.in_dim, "D": D, "centers": _np(policy.centers), "inv_two_sigma_sq": _np(inv)}


class _Frames:
    """The frames one step computed, as CompiledKinematics reads a chain's."""

    def __init__(self, frames: np.ndarray) -> None:
        self._frames = frames

    def frames(self, q: np.ndarray) -> np.ndarray:
        return self._frames


class CompiledStep:
    """One roll-out's compiled step: ``step(q)`` gives the ``HierarchyStep`` that ``h.step(q)`` would
    (q̇, kinematics, slacks, violations; ``rows`` is empty) in one C++ call. ``theta`` (B or 1, N·D) and
    ``noise`` (B or 1, N·D, or None) are the policy's weights and exploration noise for the roll-out;
    ``on_policy`` gets each step's active kernels and non-finite output rows."""

    def __init__(self, h: TaskHierarchy, plan: Any, theta: torch.Tensor, noise: torch.Tensor | None,
                 on_policy: PolicyLog) -> None:
        self.h, self._plan, self._on_policy = h, plan, on_policy
        backend = h.solver.backend
        assert isinstance(backend, ProxsuiteBackend) and backend._compiled is not None
        self._backend, self._cc = backend, backend._compiled

        def rows(t: torch.Tensor) -> np.ndarray:
            a = np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float64)
            return a.reshape(1, -1) if a.ndim == 1 else a

        self._theta, self._noise = rows(theta), None if noise is None else rows(noise)
        self._spans = []
        for lvl in h.levels:
            span, start = [], 0
            for t in lvl:
                m = t.definition.dim
                span.append((t.name, start, start + m))
                start += m
            self._spans.append(span)

    def step(self, q: torch.Tensor) -> HierarchyStep:
        """The control step at q (B,n)."""
        h, backend = self.h, self._backend
        if q.ndim != 2:
            raise InputError(f"one-call step: q must be (B, n), got shape {tuple(q.shape)}")
        q = q.detach().to(device="cpu", dtype=torch.float64)   # the robot's, as Robot.kinematics converts it
        q_np = np.ascontiguousarray(q.numpy())
        B = q.shape[0]
        sizes = (B, q.shape[1], tuple(self._plan.level_rows))
        solver = h.solver
        if sizes != solver._sizes:   # as CascadeSolver.solve: another problem size starts cold
            backend.reset()
            solver._sizes = sizes
        backend.solves += 1
        (qd, slacks, info), (frames, ee, active, bad) = self._cc.step(backend, self._plan, q_np, self._theta,
                                                                      self._noise)
        self._on_policy(torch.from_numpy(active), bad)
        kin = CompiledKinematics(h.robot.tables, q, True, _Frames(frames), compiled_rows=True)
        kin._ee = torch.from_numpy(ee)
        violations = h.slack_violations(slacks, self._spans)
        qdot = torch.from_numpy(qd)
        return HierarchyStep(qdot, kin, {}, CascadeSolution(qdot, [torch.from_numpy(w) for w in slacks], info),
                             violations)


def plan_step(h: TaskHierarchy, slot: PolicyDynamics | None = None, policy: Any = None,
              theta: torch.Tensor | None = None, noise: torch.Tensor | None = None,
              on_policy: PolicyLog | None = None, why_not: str | None = None) -> CompiledStep | None:
    """A :class:`CompiledStep` for ``h`` with ``policy`` (weights ``theta``, exploration ``noise``) in the
    policy slot ``slot`` (None: a hierarchy without one), or None where ``h.solver.one_call`` is false,
    or "auto" and a piece is not one the C++ step knows or the compiled cascade, chain and rows are not
    all selected (the reason goes to the debug log). ``why_not``: a reason the caller found already (a
    command it cannot read). With ``one_call=true`` a reason is an ``InputError`` naming the piece."""
    mode = getattr(h.solver, "one_call", "auto")
    if mode is False:
        return None
    try:
        if why_not is not None:
            raise _Unsupported(why_not)
        plan = _plan(h, slot, policy, mode)
    except _Unsupported as e:
        if mode is True:
            raise InputError(f"solver.one_call=true: {e}") from None
        log.debug("one-call step not used: %s", e)
        return None
    return CompiledStep(h, plan, torch.zeros(1, 0) if theta is None else theta, noise,
                        on_policy or (lambda active, bad: None))


def _plan(h: TaskHierarchy, slot: PolicyDynamics | None, policy: Any, mode: str | bool) -> Any:
    robot = h.robot
    if h.differentiable:
        raise _Unsupported("the step carries gradients (differentiable)")
    if robot.dtype != torch.float64 or robot.device.type != "cpu":
        raise _Unsupported(f"the robot is {robot.dtype} on {robot.device}, not CPU float64")
    backend = h.solver.backend
    if not isinstance(backend, ProxsuiteBackend) or backend._compiled is None:
        raise _Unsupported(f"the cascade is {h.solver.backend_name!r} without the compiled loop "
                           "(solver=proxsuite +solver.compiled=true)")
    if mode == "auto" and not (robot.kinematics_mode == "compiled" and robot.compiled_rows):
        raise _Unsupported("auto: the compiled chain and rows are not selected "
                           "(robot.kinematics=compiled robot.compiled_rows=true)")
    tables = robot.tables
    levels = [[_task(t, tables, robot.n_dof) for t in lvl] for lvl in h.levels]
    slots = [t for lvl in h.levels for t in lvl if type(t.dynamics) is PolicyDynamics]
    if len(slots) != (slot is not None) or (slots and slots[0].dynamics is not slot):
        raise _Unsupported(f"the hierarchy has {len(slots)} PolicyDynamics tasks, not "
                           + ("the roll-out's slot alone" if slot is not None else "none"))
    spec = _policy(slots[0], policy) if slots else {}
    from .backends.compiled_cascade import build_hint, load_extension
    ext = load_extension()
    if not hasattr(ext, "StepPlan"):   # a _cascade built from an older checkout
        raise _Unsupported(f"the built {ext.__name__} has no one-call step; {build_hint}")
    try:
        return ext.StepPlan(tables.offsets_np, tables.parents_np, tables.joint_types_np, tables.joint_index_np,
                            tables.axes_np, tables.dof_frames_np, np.ascontiguousarray(tables.dof_axes_np, np.float64),
                            tables.dof_revolute_np, tables.ancestors_np, tables.ee_frame, tables.tcp_np.reshape(3),
                            levels, spec)
    except (ValueError, TypeError) as e:   # the C++ names the task or the array
        raise _Unsupported(str(e)) from None
