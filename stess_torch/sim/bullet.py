"""BulletSim: the robot in PyBullet, joints under velocity control, gravity on.

Each batch element is its own PyBullet world (a separate physics client, so
several simulators coexist in one process); B worlds are stepped in turn.
Clearances come from PyBullet's collision geometry (``getClosestPoints``), the
simulator's own view of contact, as docs/protocol.md#the-run-directory asks for ``min_clearance``.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys

import numpy as np
import pybullet as pb
import torch

from stess_torch.sim import Simulator
from stess_torch.sim.scene import Scene

from ..errors import InputError
from .bullet_bodies import add_objects, add_obstacle
from .bullet_camera import DEFAULT_CAMERA, camera_image
from .bullet_self_collision import add_drawn_parts, exclude, exclude_adjacent, touching
from .scene_robot import off_chain_of

__all__ = ["BulletSim", "DEFAULT_CAMERA"]

@contextlib.contextmanager
def _c_stdout_silenced():
    """Send the process's C-level stdout to /dev/null for a moment: Bullet prints two lines a physics
    client when its constraint solver is switched, which would break into the progress bar."""
    fd = 1   # C's stdout, whatever Python's sys.stdout is now
    with contextlib.suppress(AttributeError, OSError, ValueError):
        sys.stdout.flush()   # Python's pending output goes out first, not into /dev/null
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


class BulletSim(Simulator):
    """PyBullet simulation of ``robot`` (fixed base) among the scene's static obstacles.

    Args:
        robot: ``Robot``; its ``urdf_path`` is loaded and ``joint_names`` are
            the velocity-controlled joints, in q's column order.
        scene: obstacles (static bodies), base pose, target (drawn, no collision).
        dt: control period (s); each :meth:`step` runs ``substeps`` physics steps of dt/substeps.
        gui: open PyBullet's GUI for the first world (one GUI per process).
        substeps: physics steps per control step.
        max_force: motor force/torque cap of the velocity motors; high, so that
            the arm tracks the commanded velocities (the hierarchy bounds q̇, not torque).
        solver_residual, solver_iterations: PyBullet constraint-solver settings; the
            tight residual is what makes velocity tracking accurate, and the
            iteration cap must let it get there: with 50 iterations a loaded,
            changing command lags by ~1e-3 rad per step and the arm stalls; the
            solver stops at the residual long before 1000 in free motion, but on the
            reaching runs' fast motions it often needs hundreds (``constraint_solver``).
        constraint_solver: "si" (Bullet's default sequential-impulse solver, a projected
            Gauss-Seidel iterated towards ``solver_residual``) or "dantzig" (Bullet's direct LCP
            solver). On the reaching experiments Dantzig tracks the commanded q̇ to rounding
            (median per-step error 8e-16 rad against 5e-8) in a quarter of the time, as the
            iterative solver often runs hundreds of its iterations there (docs/scale.md).
            Opt-in: it changes the physics, and the recorded results are the default's.
        query_distance: how far (m) ``getClosestPoints`` looks; clearances beyond it are +inf.
        extent: half size (m) of the finite bodies that stand in for infinite
            primitives (a Cylinder's length is 2·extent; a Plane is exact in
            collision, drawn as a 2·extent square).
        obstacle_margin: Bullet collision margin (m) of the obstacles; 0 makes
            clearances exact (Bullet's default rounds box edges by millimetres).
        colors: obstacle name -> RGBA for drawing.
        passive_positions: joint name -> start value of joints outside
            ``robot.joint_names``; default: the values the robot placed its
            off-chain collision spheres at, so both simulators see the same spheres.
        on_limit, limit_tolerance: see :class:`~stess_torch.sim.Simulator`.
            PyBullet itself stops joints at their URDF limits, so the default only records.
        finger_friction: lateral friction of the gripper finger links when the
            scene holds dynamic objects (``scene.objects``); they are what a grasp holds by.

    Dynamic objects (``scene.objects``) are free rigid bodies under gravity; every
    :meth:`reset` puts them back at their start pose, at rest, and opens the
    fingers again. They do not count in :meth:`clearances` (they are meant to be touched);
    :meth:`object_positions` reports where they are.

    Joints of the URDF that are movable but not in ``robot.joint_names`` (the
    gripper fingers) are held by position control; :meth:`set_gripper` moves
    the prismatic ones.
    """

    name = "bullet"
    CONSTRAINT_SOLVERS = {"si": pb.CONSTRAINT_SOLVER_LCP_SI, "dantzig": pb.CONSTRAINT_SOLVER_LCP_DANTZIG}

    def __init__(self, robot, scene: Scene, dt: float = 0.01, gui: bool = False, substeps: int = 1,
                 max_force: float = 1000.0, query_distance: float = 2.0, extent: float = 2.0,
                 solver_residual: float = 1e-12, solver_iterations: int = 1000, obstacle_margin: float = 0.0,
                 colors: dict | None = None, passive_positions: dict | None = None,
                 on_limit: str = "record", limit_tolerance: float = 1e-6, finger_friction: float = 1.0,
                 self_collision: bool = False, constraint_solver: str = "si"):
        super().__init__(robot, scene, dt=dt, on_limit=on_limit, limit_tolerance=limit_tolerance)
        if int(substeps) < 1:
            raise InputError(f"substeps must be a positive integer, got {substeps}")
        self.gui = bool(gui)
        self.substeps = int(substeps)
        self.max_force = float(max_force)
        self.query_distance = float(query_distance)
        self.extent = float(extent)
        self.obstacle_margin = float(obstacle_margin)
        self.solver_residual = float(solver_residual)
        self.solver_iterations = int(solver_iterations)
        if constraint_solver not in self.CONSTRAINT_SOLVERS:
            raise InputError(f"constraint_solver must be one of {sorted(self.CONSTRAINT_SOLVERS)}, "
                             f"got {constraint_solver!r}")
        self.constraint_solver = constraint_solver
        self.finger_friction = float(finger_friction)
        # PyBullet's self-collision (a link against its parent excluded): off by default, as it
        # adds contact forces between links that the other runs never had
        self.self_collision = bool(self_collision)
        self.colors = dict(colors or {})
        unknown = sorted(set(self.colors) - set(scene.obstacles))
        if unknown:
            raise InputError(f"colors names unknown obstacles {unknown}; obstacles are {sorted(scene.obstacles)}")
        self.urdf_path = str(robot.urdf_path)
        self._worlds: list[dict] = []  # per batch element: client id, robot body id, obstacle body ids
        # self-collision pairs touching at home, (link, static part or -1 for the robot, link), found in
        # the first world and switched off in every world (_touching, _exclude)
        self._home_pairs: list[tuple[int, int, int]] = []
        try:
            self._setup(robot, passive_positions)
        except BaseException:
            self.close()  # no physics client outlives a failed construction
            raise

    def _setup(self, robot, passive_positions) -> None:
        self._add_world(gui=self.gui)
        self._map_joints()
        # Passive joints start where the robot's collision spheres assume them (fingers open for
        # the YuMi), else at the admissible value nearest 0, and are held there.
        start = off_chain_of(robot) if passive_positions is None else dict(passive_positions)
        unknown = sorted(set(start) - set(self.passive_joint_names))
        if unknown:
            raise InputError(f"passive_positions names {unknown}; the passive joints are {self.passive_joint_names}")
        self._passive_start = [
            float(start[n]) if n in start else min(max(0.0, lo), hi)
            for n, (lo, hi) in zip(self.passive_joint_names, self._passive_limits, strict=True)
        ]
        self._worlds[0]["passive_target"] = list(self._passive_start)
        add_objects(self._worlds[0], self.scene.objects, self.urdf_path, self._passive_idx, self.finger_friction)
        self.reset(torch.as_tensor(robot.q_home, dtype=torch.float64))
        if self.self_collision:
            self._home_pairs = touching(self._worlds[0])
            exclude(self._worlds[0], self._home_pairs)

    # --- building the worlds ----------------------------------------------
    def _add_world(self, gui: bool) -> None:
        cid = pb.connect(pb.GUI if gui else pb.DIRECT)
        if cid < 0:
            raise RuntimeError("PyBullet could not open a physics client" + (" with GUI" if gui else ""))
        kw = {"physicsClientId": cid}
        pb.setGravity(0, 0, -9.81, **kw)
        pb.setTimeStep(self.dt / self.substeps, **kw)
        # Bullet's default residual threshold stops the solver early: the YuMi then drifts about
        # 1e-3 rad per second off the commanded q̇; at 1e-12 the drift is a few 1e-6 rad per second.
        pb.setPhysicsEngineParameter(solverResidualThreshold=self.solver_residual,
                                     numSolverIterations=self.solver_iterations, **kw)
        if self.constraint_solver != "si":   # the default left untouched: the recorded runs never set it
            with _c_stdout_silenced():
                pb.setPhysicsEngineParameter(constraintSolverType=self.CONSTRAINT_SOLVERS[self.constraint_solver], **kw)
        flags = pb.URDF_USE_SELF_COLLISION | pb.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT if self.self_collision else 0
        rid = pb.loadURDF(self.urdf_path, basePosition=self.scene.base_position,
                          baseOrientation=self.scene.base_orientation, useFixedBase=True, flags=flags, **kw)
        parts: list[int] = []
        if self.self_collision:
            exclude_adjacent(rid, cid, set(self.robot.link_names))
            parts = add_drawn_parts(rid, cid, self.robot, self.urdf_path, self.obstacle_margin)
        obstacles = {name: add_obstacle(cid, name, i, prim, self.colors, self.extent, self.obstacle_margin)
                     for i, (name, prim) in enumerate(self.scene.obstacles.items())}
        if self.scene.target is not None:
            vis = pb.createVisualShape(pb.GEOM_SPHERE, radius=0.015, rgbaColor=(0.1, 0.8, 0.1, 0.8), **kw)
            pb.createMultiBody(baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=vis,
                               basePosition=self.scene.target.tolist(), **kw)
        self._worlds.append({"cid": cid, "robot": rid, "obstacles": obstacles, "static_parts": parts,
                             "passive_target": list(self._passive_start) if self._worlds else []})
        if len(self._worlds) > 1:  # the first world's joints are mapped only after it exists
            add_objects(self._worlds[-1], self.scene.objects, self.urdf_path, self._passive_idx,
                        self.finger_friction)
            exclude(self._worlds[-1], self._home_pairs)

    def _map_joints(self) -> None:
        w = self._worlds[0]
        by_name, movable = {}, []
        for j in range(pb.getNumJoints(w["robot"], physicsClientId=w["cid"])):
            info = pb.getJointInfo(w["robot"], j, physicsClientId=w["cid"])
            name, jtype = info[1].decode(), info[2]
            by_name[name] = j
            if jtype != pb.JOINT_FIXED:
                movable.append((name, j, jtype, float(info[8]), float(info[9]), float(info[10])))
        missing = [n for n in self.joint_names if n not in by_name]
        if missing:
            raise InputError(f"joints {missing} of robot.joint_names are not in {self.urdf_path}; "
                             f"its movable joints are {[m[0] for m in movable]}")
        self._joint_idx = [by_name[n] for n in self.joint_names]
        passive = [m for m in movable if m[0] not in self.joint_names]
        self.passive_joint_names = [m[0] for m in passive]
        self._passive_idx = [m[1] for m in passive]
        # PyBullet reports lower > upper for joints without limits.
        self._passive_limits = [(lo, hi) if lo <= hi else (-math.inf, math.inf) for _, _, _, lo, hi, _ in passive]
        # Without objects to grasp the fingers are held as rigidly as the arm is driven (max_force): the
        # controller's spheres assume them where they started, and at their URDF effort (the Panda's 20 N)
        # wild accelerations threw them up to 25 mm off, past the spheres and beyond their limits.
        # With objects the URDF effort stays: it is the grip force.
        self._passive_force = [f if f > 0 and self.scene.objects else self.max_force for *_, f in passive]
        self.gripper_joint_names = [m[0] for m in passive if m[2] == pb.JOINT_PRISMATIC]
        self._gripper = [i for i, m in enumerate(passive) if m[2] == pb.JOINT_PRISMATIC]

    def _resize(self, batch: int) -> None:
        while len(self._worlds) < batch:
            self._add_world(gui=False)
        while len(self._worlds) > batch:
            pb.disconnect(physicsClientId=self._worlds.pop()["cid"])
        self.batch_size = batch

    # --- control -----------------------------------------------------------
    def _hold_passive(self, w: dict) -> None:
        if self._passive_idx:
            pb.setJointMotorControlArray(w["robot"], self._passive_idx, pb.POSITION_CONTROL,
                                         targetPositions=w["passive_target"], forces=self._passive_force,
                                         physicsClientId=w["cid"])

    def _command(self, w: dict, qdot_row: list[float]) -> None:
        pb.setJointMotorControlArray(w["robot"], self._joint_idx, pb.VELOCITY_CONTROL, targetVelocities=qdot_row,
                                     forces=[self.max_force] * self.n_dof, physicsClientId=w["cid"])

    def _read(self) -> None:
        pos, vel = [], []
        for w in self._worlds:
            states = pb.getJointStates(w["robot"], self._joint_idx, physicsClientId=w["cid"])
            pos.append([s[0] for s in states])
            vel.append([s[1] for s in states])
        self._q = torch.tensor(pos, dtype=torch.float64)
        self._qd = torch.tensor(vel, dtype=torch.float64)

    def reset(self, q0) -> torch.Tensor:
        """Put each of the B worlds at its row of q0 (B,n) (or (n,)), at rest. Returns q (B,n)."""
        q, _ = self._batched(q0, "q0", None)
        self.limit_excess = self._check_limits(q, "reset")
        self._resize(q.shape[0])
        for w, row in zip(self._worlds, q.tolist(), strict=True):
            for j, v in zip(self._joint_idx, row, strict=True):
                pb.resetJointState(w["robot"], j, v, targetVelocity=0.0, physicsClientId=w["cid"])
            # A new roll-out starts with the fingers where they started (open) and the objects back in place.
            w["passive_target"] = list(self._passive_start)
            for j, v in zip(self._passive_idx, w["passive_target"], strict=True):
                pb.resetJointState(w["robot"], j, v, targetVelocity=0.0, physicsClientId=w["cid"])
            for name, body in w.get("objects", {}).items():
                obj = self.scene.objects[name]
                pb.resetBasePositionAndOrientation(body, list(obj.position), list(obj.orientation),
                                                   physicsClientId=w["cid"])
                pb.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=w["cid"])
            self._command(w, [0.0] * self.n_dof)
            self._hold_passive(w)
        self._read()
        return self.q

    def step(self, qdot) -> torch.Tensor:
        """Command joint velocities qdot (B,n) (or (n,) when B = 1) for dt; returns the measured q, same rank."""
        qd, unbatched = self._batched(qdot, "qdot", self.batch_size)
        for w, row in zip(self._worlds, qd.tolist(), strict=True):
            self._command(w, row)
            for _ in range(self.substeps):
                pb.stepSimulation(physicsClientId=w["cid"])
        self._read()
        self.limit_excess = torch.maximum(self.limit_excess, self._check_limits(self._q, "step"))
        return self._q[0] if unbatched else self._q

    @property
    def q(self) -> torch.Tensor:
        return self._q

    @property
    def qd(self) -> torch.Tensor:
        """Measured joint velocities (B,n)."""
        return self._qd

    def set_gripper(self, opening) -> None:
        """Drive every gripper finger (prismatic passive joint) to ``opening`` (m, each finger's joint value).

        ``opening`` is a float (all worlds) or (B,); it must lie in the fingers'
        URDF limits. The fingers move under position control from the next step on.
        """
        if not self._gripper:
            raise InputError(f"robot {self.robot.name!r} has no gripper joints (prismatic joints outside joint_names)")
        o = torch.as_tensor(opening, dtype=torch.float64).reshape(-1)
        if o.numel() not in (1, self.batch_size):
            raise InputError(f"opening must be a float or have shape ({self.batch_size},), got {tuple(o.shape)}")
        for g in self._gripper:
            lo, hi = self._passive_limits[g]
            if (o < lo - 1e-12).any() or (o > hi + 1e-12).any():
                raise InputError(f"opening {o.tolist()} outside the limits [{lo}, {hi}] "
                                 f"of {self.passive_joint_names[g]!r}")
        for w, val in zip(self._worlds, o.expand(self.batch_size).tolist(), strict=True):
            for g in self._gripper:
                w["passive_target"][g] = val
            self._hold_passive(w)

    def gripper_opening(self) -> torch.Tensor:
        """(B,) measured finger joint value (m), the mean over the gripper's fingers."""
        if not self._gripper:
            raise InputError(f"robot {self.robot.name!r} has no gripper joints")
        idx = [self._passive_idx[g] for g in self._gripper]
        vals = [[s[0] for s in pb.getJointStates(w["robot"], idx, physicsClientId=w["cid"])] for w in self._worlds]
        return torch.tensor(vals, dtype=torch.float64).mean(dim=1)

    def object_positions(self) -> dict[str, torch.Tensor]:
        """Object name -> (B,3) world position of the object frame in every world."""
        out = {}
        for name in self.scene.objects:
            out[name] = torch.tensor([pb.getBasePositionAndOrientation(w["objects"][name], physicsClientId=w["cid"])[0]
                                      for w in self._worlds], dtype=torch.float64)
        return out

    def object_contacts(self, name: str) -> torch.Tensor:
        """(B,) bool: the robot touches object ``name`` (contact points of the last step)."""
        if name not in self.scene.objects:
            raise InputError(f"unknown object {name!r}; objects are {sorted(self.scene.objects)}")
        return torch.tensor([len(pb.getContactPoints(w["robot"], w["objects"][name], physicsClientId=w["cid"])) > 0
                             for w in self._worlds])

    # --- collisions ----------------------------------------------------------
    def clearances(self) -> dict[str, torch.Tensor]:
        """Obstacle name -> (B,) min signed distance (m) over robot links (PyBullet; +inf beyond query_distance)."""
        out = {}
        for name in self.scene.obstacles:
            vals = []
            for w in self._worlds:
                pts = pb.getClosestPoints(w["robot"], w["obstacles"][name], self.query_distance,
                                          physicsClientId=w["cid"])
                vals.append(min((p[8] for p in pts), default=math.inf))
            out[name] = torch.tensor(vals, dtype=torch.float64)
        return out

    def contacts(self, index: int = 0) -> list[tuple[str, str, float]]:
        """(robot link, obstacle, signed distance) of the contact points of world ``index`` found by the last step."""
        w = self._worlds[index]
        links = {-1: pb.getBodyInfo(w["robot"], physicsClientId=w["cid"])[0].decode()}
        for j in range(pb.getNumJoints(w["robot"], physicsClientId=w["cid"])):
            links[j] = pb.getJointInfo(w["robot"], j, physicsClientId=w["cid"])[12].decode()
        out = []
        for name, oid in w["obstacles"].items():
            for p in pb.getContactPoints(w["robot"], oid, physicsClientId=w["cid"]):
                out.append((links[p[3]], name, float(p[8])))
        return out

    def self_contacts(self) -> torch.Tensor:
        """(B,) number of contact points of the robot with itself after the last step, its drawn-only
        static links included (0 unless built with ``self_collision=True``; a link and its parent never
        count, nor a link and its nearest ancestor with geometry, nor two off-chain links on one chain link)."""
        return torch.tensor([len(pb.getContactPoints(w["robot"], w["robot"], physicsClientId=w["cid"]))
                             + sum(len(pb.getContactPoints(w["robot"], b, physicsClientId=w["cid"]))
                                   for b in w.get("static_parts", ()))
                             for w in self._worlds], dtype=torch.long)

    # --- output ----------------------------------------------------------------
    def render(self, width: int = 320, height: int = 240, camera: dict | None = None, index: int = 0) -> np.ndarray:
        """RGB image (height, width, 3) uint8 of world ``index``; ``camera`` overrides keys of :data:`DEFAULT_CAMERA`
        (target, distance, yaw, pitch, fov in degrees) or gives ``{"view": 16 floats, "projection": 16 floats}``."""
        if not 0 <= index < self.batch_size:
            raise InputError(f"index must be in [0, {self.batch_size}), got {index}")
        return camera_image(self._worlds[index]["cid"], width, height, camera)

    def close(self) -> None:
        """Disconnect every physics client; idempotent."""
        for w in self._worlds:
            try:
                pb.disconnect(physicsClientId=w["cid"])
            except pb.error:  # already gone (e.g. the GUI window was closed)
                pass
        self._worlds = []

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
