"""The scene a roll-out runs in: robot name and base pose, named obstacles, target.

A :class:`Scene` is simulator-agnostic: both simulators build their collision
world from it, and ``scene.json`` records it so that a run can be rebuilt in
either simulator later, by anyone: the robot entry names the URDF by package
and resource (``{"package": "stess_torch", "resource": "assets/yumi/yumi_right.urdf"}``,
or ``pybullet_data`` for the Panda and the iiwa), so it resolves after a wheel
install; only a user's own URDF is an absolute path. It also records the chain
(joint names, end-effector link, TCP offset) and the values the joints off the
chain (the fingers) were held at; :meth:`Scene.load_robot` rebuilds the robot
from all that.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from stess_torch.geometry import Box, Cylinder, Plane, Sphere, primitive_from_dict, primitive_to_dict

from ..errors import InputError
from . import scene_robot
from .scene_object import SceneObject
from .scene_robot import off_chain_of, rebuild_keys, urdf_entry
from .scene_values import floats, joint_values, unit_quaternion

if TYPE_CHECKING:   # robot.py is imported lazily: building a Scene needs no URDF machinery
    from stess_torch.robot import Robot

__all__ = ["OBSTACLE_TYPES", "Scene", "SceneObject", "yaw_quaternion"]

OBSTACLE_TYPES = (Box, Sphere, Plane, Cylinder)

def _auto_name(prim, taken: set[str]) -> str:
    base = type(prim).__name__.lower()
    i = 0
    while f"{base}_{i}" in taken:
        i += 1
    return f"{base}_{i}"


def yaw_quaternion(degrees: float) -> tuple:
    """(x, y, z, w) of a rotation by ``degrees`` about the world z axis."""
    h = math.radians(float(degrees)) / 2
    return (0.0, 0.0, math.sin(h), math.cos(h))


@dataclass(eq=False)
class Scene:
    """A robot placed in a world of static obstacles, with an optional reach target.

    Args:
        robot_name: the name ``Robot.load`` knows the robot by ("yumi_right", ...).
        base_position: (3,) world position of the robot's URDF root frame.
        base_orientation: (4,) unit quaternion (x, y, z, w) of that frame.
        obstacles: name -> primitive (``geometry.Box``, ``Sphere``, ``Plane``,
            ``Cylinder``); a list of primitives is accepted and named
            ``box_0``, ``sphere_0``, ... in order.
        target: (3,) world position the task reaches for, or None.
        objects: name -> :class:`SceneObject`, dynamic bodies (not obstacles:
            they do not count in clearances); reset to their start pose with the robot.
        extra: free-form, JSON-serialisable experiment data written to scene.json.
        urdf, joint_names, ee_link, tcp_offset, off_chain_joint_positions, q_home,
            sphere_fit: what a scene.json said about the robot; filled by
            :meth:`from_json` so that a replay can rebuild it (:meth:`load_robot`) and
            check its column order. None where an older scene.json has no such key
            (q_home and sphere_fit are recorded for robots that are not built in only).
        built_in: False when scene.json says the robot is not the built-in one of its name
            (``robot=urdf`` on a built-in robot's file); package_dirs: where its URDF's
            ``package://`` URIs were found; urdf_sha256: the URDF file's SHA-256 when it ran, so a
            replay can tell an edited file from the one the run used.
    """

    robot_name: str
    base_position: tuple = (0.0, 0.0, 0.0)
    base_orientation: tuple = (0.0, 0.0, 0.0, 1.0)
    obstacles: dict = field(default_factory=dict)
    target: torch.Tensor | None = None
    extra: dict = field(default_factory=dict)
    urdf: str | dict | None = None
    joint_names: list[str] | None = None
    objects: dict = field(default_factory=dict)
    ee_link: str | None = None
    tcp_offset: tuple | None = None
    off_chain_joint_positions: dict[str, float] | None = None
    q_home: list[float] | None = None
    sphere_fit: dict | None = None
    built_in: bool | None = None
    package_dirs: list[str] | None = None
    urdf_sha256: str | None = None

    def __post_init__(self):
        if not isinstance(self.robot_name, str) or not self.robot_name:
            raise InputError(f"Scene.robot_name must be a non-empty string, got {self.robot_name!r}")
        self.base_position = floats(self.base_position, "base_position", 3)
        self.base_orientation = unit_quaternion(self.base_orientation, "Scene.base_orientation")
        self.obstacles = self._named(self.obstacles)
        if self.target is not None:
            self.target = torch.tensor(floats(self.target, "target", 3), dtype=torch.float64)
        if not isinstance(self.objects, dict):
            raise InputError(f"Scene.objects must be a dict name -> SceneObject, got {type(self.objects).__name__}")
        for name, obj in self.objects.items():
            if not isinstance(obj, SceneObject):
                raise InputError(f"scene object {name!r} is a {type(obj).__name__}, not a SceneObject")
            if name in self.obstacles:
                raise InputError(f"scene object {name!r} has the name of an obstacle")
        if not isinstance(self.extra, dict):
            raise InputError(f"Scene.extra must be a dict, got {type(self.extra).__name__}")
        if self.tcp_offset is not None:
            self.tcp_offset = floats(self.tcp_offset, "tcp_offset", 3)
        if self.off_chain_joint_positions is not None:
            self.off_chain_joint_positions = joint_values(self.off_chain_joint_positions,
                                                           "robot.off_chain_joint_positions")

    @staticmethod
    def _named(obstacles) -> dict:
        if isinstance(obstacles, dict):
            items = list(obstacles.items())
        else:
            items = []
            taken: set[str] = set()
            for prim in obstacles:
                name = _auto_name(prim, taken)
                taken.add(name)
                items.append((name, prim))
        out = {}
        for name, prim in items:
            if not isinstance(name, str) or not name:
                raise InputError(f"obstacle names must be non-empty strings, got {name!r}")
            if name in out:
                raise InputError(f"obstacle name {name!r} is used twice")
            if not isinstance(prim, OBSTACLE_TYPES):
                raise InputError(
                    f"obstacle {name!r} is a {type(prim).__name__}; supported: "
                    + ", ".join(t.__name__ for t in OBSTACLE_TYPES)
                )
            out[name] = prim
        return out

    @property
    def has_identity_base(self) -> bool:
        """True when the robot's root frame is the world frame."""
        return all(abs(c) < 1e-12 for c in self.base_position) and abs(abs(self.base_orientation[3]) - 1) < 1e-12

    def to_dict(self, robot) -> dict:
        """The scene.json content for ``robot``, whose name must match.

        Keys: robot (name, urdf (see :func:`urdf_entry`), base_position,
        base_orientation, joint_names, ee_link, tcp_offset, off_chain_joint_positions),
        obstacles (``geometry.primitive_to_dict`` entries, in insertion order),
        target; plus ``objects`` and ``extra`` when not empty.
        """
        if robot.name != self.robot_name:
            raise InputError(f"scene is for robot {self.robot_name!r}, got robot {robot.name!r}")
        out = {
            "robot": {
                "name": self.robot_name,
                "urdf": urdf_entry(robot.urdf_path),
                "base_position": list(self.base_position),
                "base_orientation": list(self.base_orientation),
                "joint_names": list(robot.joint_names),
                "ee_link": robot.ee_link,
                "tcp_offset": [float(c) for c in robot.tcp_offset.tolist()],
                "off_chain_joint_positions": off_chain_of(robot),
                **rebuild_keys(robot),
            },
            "obstacles": [primitive_to_dict(name, prim) for name, prim in self.obstacles.items()],
            "target": None if self.target is None else self.target.tolist(),
        }
        if self.objects:
            out["objects"] = [obj.to_dict(name) for name, obj in self.objects.items()]
        if self.extra:
            out["extra"] = self.extra
        return out

    def to_json(self, path, robot) -> Path:
        """Write scene.json for ``robot`` to ``path``; returns the path."""
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(robot), indent=2) + "\n")
        return path

    @classmethod
    def from_dict(cls, data: dict) -> Scene:
        """Inverse of :meth:`to_dict`."""
        for key in ("robot", "obstacles"):
            if key not in data:
                raise InputError(f"scene.json lacks key {key!r}")
        rob = data["robot"]
        if "name" not in rob:
            raise InputError("scene.json robot entry lacks key 'name'")
        obstacles = []
        for entry in data["obstacles"]:
            if "name" not in entry:
                raise InputError(f"scene.json obstacle entry lacks key 'name': {entry}")
            obstacles.append((entry["name"], primitive_from_dict(entry)))
        names = [n for n, _ in obstacles]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise InputError(f"scene.json obstacle names are not unique: {dupes}")
        return cls(
            robot_name=rob["name"],
            base_position=rob.get("base_position", (0.0, 0.0, 0.0)),
            base_orientation=rob.get("base_orientation", (0.0, 0.0, 0.0, 1.0)),
            obstacles=dict(obstacles),
            target=data.get("target"),
            extra=data.get("extra", {}),
            objects={e.get("name", f"object_{i}"): SceneObject.from_dict(e)
                     for i, e in enumerate(data.get("objects", []))},
            urdf=rob.get("urdf"),
            joint_names=rob.get("joint_names"),
            ee_link=rob.get("ee_link"),
            tcp_offset=rob.get("tcp_offset"),
            off_chain_joint_positions=rob.get("off_chain_joint_positions"),
            q_home=rob.get("q_home"),
            sphere_fit=rob.get("sphere_fit"),
            built_in=rob.get("built_in"),
            package_dirs=rob.get("package_dirs"),
            urdf_sha256=rob.get("urdf_sha256"),
        )

    @classmethod
    def from_json(cls, path) -> Scene:
        """Read a scene.json written by :meth:`to_json`; InputError naming the file if it cannot."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise InputError(f"{path}: not a readable scene.json ({e})") from None
        if not isinstance(data, dict):
            raise InputError(f"{path}: expected a JSON object, found {type(data).__name__}")
        try:
            return cls.from_dict(data)
        except InputError as e:
            raise InputError(f"{path}: {e}") from None

    def load_robot(self, dtype: torch.dtype = torch.float64) -> Robot:
        """The robot this scene recorded: same URDF, chain, TCP and off-chain joint values.

        A built-in robot (``KNOWN_ROBOTS``) keeps its own q_home and collision
        spheres; keys an older scene.json lacks fall back to the built-in ones
        (``Robot.load``). Another robot needs its URDF and ``ee_link`` recorded.
        """
        return scene_robot.load_robot(self, dtype)

    def check_robot(self, robot) -> None:
        """Raise if ``robot`` is not the robot this scene was made (or recorded) for."""
        scene_robot.check_robot(self, robot)
