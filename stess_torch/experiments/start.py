"""A start configuration for an arm that came without one (``robot=urdf`` and no ``robot.q_home``).

The reach experiments are written for the YuMi (``exp.geometry_robot``) and placed on another arm
relative to its start end effector, scaled by the ratio of the two arms' reaches
(``reach.place_for_robot``). An arm given only by its URDF has no start of its own: the middle of
its joint limits often points it straight up, with the plate through its links. ``choose_start``
picks one instead, deterministically:

1. the end effector's goal is the YuMi's start end effector, seen from the chain's root and
   scaled by the reach ratio: the placed geometry is then a scaled copy of the YuMi's world; where
   no start passes (3.), the goal is moved along its line from the root (``_GOAL_SCALES``);
2. damped least squares from the middle of the limits and from seeded draws inside them, each
   pulled towards the middle of the limits in the null space, never nearer a limit than 10 % of
   its range; then again from the solutions, the collision spheres pushed off the plate (placed
   for the first of them) in the null space as well;
3. of the solutions that reach the goal, those whose collision spheres keep 2 cm beyond
   ``exp.clearance_margin`` from the placed plate, whose meshes touch nowhere in PyBullet (links
   next to each other aside) and from which the same least squares reaches the placed target;
4. of those, the one farthest from its joint limits (in fractions of each range).

It runs where the setup is built (a run, its workers, a replay, the viewer) and gives the same
start each time: the seeds are fixed, and scene.json records no q_home for such an arm.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

import torch

from ..errors import ConfigError
from ..geometry import Box, axis_rotation
from ..sim.bullet_self_collision import MeshSelfContacts
from .specs import ReachSpec

__all__ = ["choose_start", "goal_for_robot", "reference_arm"]

_SEEDS = 48            # draws besides the middle of the limits
_ITERATIONS = 150
_LIMIT_FRACTION = 0.1  # of each joint's range kept free at either end
_TOLERANCE = 1e-3      # m: a goal or the target counts as reached within this
_PLATE_ROOM = 0.02     # m beyond exp.clearance_margin between the spheres and the plate at the start
# The goal's distance from the chain root, as multiples of goal_for_robot's, tried in this order: the
# YuMi's root is its body, which puts the goal too near the shoulder of an arm that stands on its base.
_GOAL_SCALES = (1.0, 1.15, 1.3, 1.45, 0.85)


@functools.lru_cache(maxsize=4)
def reference_arm(name: str):
    """The known arm an experiment's geometry is written for (``exp.geometry_robot``), loaded once a
    process: choosing a start places the geometry for many candidates. Read only."""
    from ..robot import KNOWN_ROBOTS, Robot  # lazily: only a moved experiment loads the reference arm

    if name not in KNOWN_ROBOTS:
        raise ConfigError(f"exp.geometry_robot={name!r} is not a known robot {sorted(KNOWN_ROBOTS)}")
    return Robot.load(name)


def _reference(spec: ReachSpec):
    if spec.geometry_robot is None:
        raise ConfigError("exp.geometry_robot=null (absolute geometry) and the robot has no start of its own: "
                          "give one with robot.q_home=[...] (or exp.start_q=[...])")
    return reference_arm(spec.geometry_robot)


def goal_for_robot(spec: ReachSpec, robot) -> tuple[torch.Tensor, torch.Tensor]:
    """(origin (3,), goal (3,)): ``robot``'s chain root, and where its start end effector goes first: the
    reference arm's, seen from its chain root, scaled by the reach ratio."""
    ref = _reference(spec)
    p_ref = ref.kinematics(ref.q_home.unsqueeze(0)).ee_position()[0]
    o_ref, r_ref = ref.reach()
    origin, radius = robot.reach()
    return origin, origin + (radius / r_ref) * (p_ref - o_ref)


def _bounds(robot) -> tuple[torch.Tensor, torch.Tensor]:
    lo, hi = robot.q_lower, robot.q_upper
    bounded = torch.isfinite(lo) & torch.isfinite(hi)
    lo = torch.where(bounded, lo, torch.full_like(lo, -math.pi))
    hi = torch.where(bounded, hi, torch.full_like(hi, math.pi))
    return lo, hi


def _solve(robot, q: torch.Tensor, goals: torch.Tensor, away: Box | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(q (B,n), error (B,)): damped least squares on the end-effector position, in the inner limits;
    in its null space pulled to the middle of the limits and, given ``away``, the spheres pushed off it."""
    lo, hi = _bounds(robot)
    span = hi - lo
    inner_lo, inner_hi, mid = lo + _LIMIT_FRACTION * span, hi - _LIMIT_FRACTION * span, (lo + hi) / 2
    eye3 = torch.eye(3, dtype=q.dtype)
    eye_n = torch.eye(q.shape[1], dtype=q.dtype)
    for _ in range(_ITERATIONS):
        kin = robot.kinematics(q)
        e = goals - kin.ee_position()
        J = kin.ee_jacobian()
        inv = torch.linalg.inv(J @ J.mT + 1e-4 * eye3)
        pinv = J.mT @ inv
        pull = 0.1 * (mid - q) / span
        if away is not None and robot.collision_spheres:
            c = kin.sphere_centers()
            gap = (_PLATE_ROOM + 0.05 - (away.signed_distance(c) - robot.sphere_radii)).clamp(min=0)   # (B,S)
            push = (away.distance_gradient(c) * gap.unsqueeze(-1)).unsqueeze(-2) @ kin.sphere_jacobians()
            pull = pull + 2.0 * push.squeeze(-2).sum(dim=1)
        dq = (pinv @ e.unsqueeze(-1)).squeeze(-1) + ((eye_n - pinv @ J) @ pull.unsqueeze(-1)).squeeze(-1)
        step = dq.abs().amax(dim=1, keepdim=True).clamp(min=0.2) / 0.2   # at most 0.2 rad a joint per step
        q = torch.maximum(torch.minimum(q + dq / step, inner_hi), inner_lo)
    return q, (goals - robot.kinematics(q).ee_position()).norm(dim=1)


def _limit_room(robot, q: torch.Tensor) -> torch.Tensor:
    """(B,) the smallest distance of any joint to its nearer limit, as a fraction of that joint's range."""
    lo, hi = _bounds(robot)
    return torch.minimum(q - lo, hi - q).div(hi - lo).amin(dim=1)


def _plate(spec: ReachSpec) -> Box:
    pc = spec.plate
    return Box(torch.tensor(pc.center, dtype=torch.float64), torch.tensor(pc.half_extents, dtype=torch.float64),
               axis_rotation("z", pc.yaw_deg))


def _plate_clearance(robot, spec: ReachSpec, q: torch.Tensor) -> float:
    plate = _plate(spec)
    if not robot.collision_spheres:
        return math.inf
    centers = robot.kinematics(q.unsqueeze(0)).sphere_centers()[0]
    return float((plate.signed_distance(centers) - robot.sphere_radii).min())


def _passing(spec: ReachSpec, robot, place, q: torch.Tensor, reached: list[int],
             found: dict[str, int]) -> int | None:
    """The candidate among ``reached`` farthest from its limits that clears the plate, reaches the target and
    touches nowhere; counts in ``found`` how many got how far."""
    placed = {i: place(spec, robot, q[i]) for i in reached}
    clear = [i for i in reached
             if _plate_clearance(robot, placed[i], q[i]) >= spec.clearance_margin + _PLATE_ROOM]
    found["clear the plate"] += len(clear)
    if not clear:
        return None
    targets = torch.tensor([placed[i].target for i in clear], dtype=torch.float64)
    _, terr = _solve(robot, q[clear], targets)
    to_target = [i for i, e in zip(clear, terr.tolist(), strict=True) if e < _TOLERANCE]
    found["reach the target"] += len(to_target)
    if not to_target:
        return None
    room = _limit_room(robot, q[to_target]).tolist()
    contacts = MeshSelfContacts(robot)
    try:
        for _, i in sorted(zip(room, to_target, strict=True), key=lambda t: -t[0]):   # stable: ties by index
            if not contacts.touching(q[i]):
                found["touch nowhere"] += 1
                return i
    finally:
        contacts.close()
    return None


def choose_start(spec: ReachSpec, robot, place: Callable[[ReachSpec, Any, torch.Tensor], ReachSpec]) -> torch.Tensor:
    """(n,) a start for ``robot`` in this experiment (module docstring); ConfigError naming the keys that
    give one by hand when no candidate passes. ``place(spec, robot, start)``: the geometry placed for
    that start (``reach.place_for_robot``, handed in: that module imports this one)."""
    origin, goal = goal_for_robot(spec, robot)
    lo, hi = _bounds(robot)
    span = hi - lo
    gen = torch.Generator().manual_seed(0)
    draws = lo + span * (_LIMIT_FRACTION + (1 - 2 * _LIMIT_FRACTION) * torch.rand(_SEEDS, robot.n_dof,
                                                                                  dtype=torch.float64, generator=gen))
    seeds = torch.cat([((lo + hi) / 2).unsqueeze(0), draws])
    found = {"reach the goal": 0, "clear the plate": 0, "reach the target": 0, "touch nowhere": 0}
    for scale in _GOAL_SCALES:
        goals = (origin + scale * (goal - origin)).expand(len(seeds), 3)
        q, err = _solve(robot, seeds, goals)
        reached = (err < _TOLERANCE).nonzero().flatten().tolist()
        if reached:   # again from there, the spheres pushed off the plate as placed for the first of them
            q, err = _solve(robot, q, goals, away=_plate(place(spec, robot, q[reached[0]])))
            reached = (err < _TOLERANCE).nonzero().flatten().tolist()
        found["reach the goal"] += len(reached)
        best = _passing(spec, robot, place, q, reached, found) if reached else None
        if best is not None:
            return q[best].clone()
    counts = ", ".join(f"{n} {what}" for what, n in found.items())
    raise ConfigError(
        f"robot {robot.name!r} has no q_home, and no start was found with its end effector "
        f"({robot.ee_link!r} + robot.tcp_offset) near {[round(float(x), 3) for x in goal]}, clear of the "
        f"plate and itself, the target in reach (of {len(seeds)} tries at {len(_GOAL_SCALES)} distances: "
        f"{counts}); give one with robot.q_home=[{robot.n_dof} numbers in joint order {robot.joint_names}], "
        f"or put the TCP where the tool's tip is with robot.tcp_offset=[x, y, z]")
