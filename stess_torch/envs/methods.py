"""How ``safety=`` and the reach env ids combine: the id names the scene, ``safety`` the action layer.

Every reach id (``ReachAvoid``, ``ReachPlane``, their ``*Random`` and ``*Unsafe`` twins, ``Reach``)
takes ``safety=<method>`` (safety/__init__.py lists them); the scene, target, reward, observation
and action space stay the id's. Without it the safe ids run ``stess`` and the ``*Unsafe`` ids
(``safe=False``) run ``none``; an ``*Unsafe`` id with any other method is that method on the same
scene (``ReachAvoidUnsafe-v0`` with ``safety="qp_filter"`` is ``ReachAvoid-v0`` with it), except
``stess``, which an unsafe id refuses. ``safety_options`` holds the method's parameters:
``penalty``: ``weight`` (w, default 1.0); ``atacom``: ``gain`` (K_c, default 5.0); the others none
(the Lagrangian's multiplier lives with the learner: safety/lagrangian_sb3.py).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..errors import InputError
from ..experiments.reach import MOVE
from ..hierarchy.task_hierarchy import TaskHierarchy
from ..robot import Robot
from ..safety import Atacom, LayerStep, QPFilter, check_method, check_weight

__all__ = ["ActionLayer", "action_layer", "layer_info", "resolve_safety", "unsafe_hierarchy"]

#: What the env calls each step: a TaskHierarchy or one of the filters (both: ``.step(q, kin)``, ``.solver``).
ActionLayer = TaskHierarchy | QPFilter | Atacom

# Levels the baseline drops (clearance) or moves beside the movement (projection); joint limits stay on top.
_DROP, _BESIDE_MOVE = ("avoid_plate",), ("on_plane",)


def resolve_safety(safe: bool, safety: str | None) -> str:
    """The method an env runs: ``safety``, else ``stess`` for a safe id and ``none`` for an unsafe one."""
    if safety is None:
        return "stess" if safe else "none"
    method = check_method(safety)
    if method == "stess" and not safe:
        raise InputError("safety='stess' on an *Unsafe id (safe=False): use the safe id, e.g. ReachAvoid-v0")
    return method


def unsafe_hierarchy(h: TaskHierarchy, robot: Robot, solver: str | Mapping[str, Any]) -> TaskHierarchy:
    """``h`` without its clearance level, its projection (if any) moved into the movement's level."""
    kept, beside = [], []
    for lvl in h.levels:
        names = [t.name for t in lvl]
        if any(n in _DROP for n in names):
            continue
        if any(n in _BESIDE_MOVE for n in names):
            beside.extend(lvl)
        elif any(n == MOVE for n in names):
            kept.append(list(lvl) + beside)
        else:
            kept.append(list(lvl))
    return TaskHierarchy(robot, kept, solver=solver, damping=h.solver.damping)


def action_layer(h: TaskHierarchy, robot: Robot, solver: str | Mapping[str, Any], method: str,
                 options: Mapping[str, Any] | None = None) -> tuple[ActionLayer, float]:
    """(the action layer of ``method`` over the safe hierarchy ``h``, the reward's cost weight w).

    The layer's hierarchy holds the policy slot (the movement task), so ``slot_dynamics`` finds it.
    """
    opts = dict(options or {})
    weight = check_weight(opts.pop("weight", 1.0)) if method == "penalty" else 0.0
    gain = opts.pop("gain", 5.0) if method == "atacom" else None
    if opts:
        raise InputError(f"safety_options {sorted(opts)}: not options of safety={method!r} "
                         f"(penalty: weight; atacom: gain; the others take none)")
    if method == "stess":
        return h, weight
    unsafe = unsafe_hierarchy(h, robot, solver)
    if method in ("none", "penalty", "lagrangian"):
        return unsafe, weight
    # The filters: the movement level alone gives q̇_cmd; the safety tasks above it give the rows.
    constraints = [t for lvl in h.levels for t in lvl if t.name != MOVE and t.name not in _BESIDE_MOVE]
    command = TaskHierarchy(robot, [unsafe.levels[-1]], solver=solver, damping=h.solver.damping)
    if method == "qp_filter":
        return QPFilter(command, constraints), weight
    try:
        k = float(gain)   # type: ignore[arg-type]  # a bad value is named below
    except (TypeError, ValueError):
        raise InputError(f"safety_options.gain must be a number > 0, got {gain!r}") from None
    return Atacom(command, constraints, robot.qd_max, gain=k), weight


def layer_info(step: Any) -> dict[str, Any]:
    """A filter step's own info fields (none for the hierarchy's steps)."""
    return step.info if isinstance(step, LayerStep) else {}
