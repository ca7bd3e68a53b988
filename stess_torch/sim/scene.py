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
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING

import torch

from stess_torch.geometry import (
    Box,
    Cylinder,
    Plane,
    Sphere,
    primitive_from_dict,
    primitive_to_dict,
    quaternion_to_matrix,
)
from stess_torch.robot.spheres import FitOptions

from ..errors import InputError

if TYPE_CHECKING:   # robot.py is imported lazily: building a Scene needs no URDF machinery
    from stess_torch.robot import Robot

OBSTACLE_TYPES = (Box, Sphere, Plane, Cylinder)
PART_TYPES = (Box, Sphere)

# Older scene.json files stored URDF paths relative to the checkout (the folder above the package).
REPO_ROOT = Path(__file__).resolve().parents[2]


def _package_roots() -> dict[str, Path]:
    """The packages a scene.json may name a URDF in, and where they are installed.

    A fixed list: resolving a file must not import whatever package a foreign file names.
    """
    roots = {"stess_torch": Path(__file__).resolve().parents[1]}
    try:
        import pybullet_data

        roots["pybullet_data"] = Path(pybullet_data.getDataPath()).resolve()
    except ImportError:  # only the Panda and the iiwa need it
        pass
    return roots


def urdf_entry(path) -> str | dict:
    """scene.json's form of a URDF path: package + resource inside a known package, else absolute."""
    urdf = Path(path).resolve()
    for package, root in _package_roots().items():
        if urdf.is_relative_to(root):
            return {"package": package, "resource": urdf.relative_to(root).as_posix()}
    return str(urdf)


def resolve_urdf(entry: str | dict) -> Path:
    """The file a scene.json ``robot.urdf`` entry names (see :func:`urdf_entry`); InputError if none."""
    if isinstance(entry, dict):
        package, resource = entry.get("package"), entry.get("resource")
        roots = _package_roots()
        if package not in roots:
            raise InputError(f"scene.json robot.urdf: package {package!r} is not one of {sorted(roots)}")
        rel = PurePosixPath(str(resource or ""))
        if not resource or rel.is_absolute() or ".." in rel.parts:
            raise InputError(f"scene.json robot.urdf: resource {resource!r} must be a path inside {package}")
        path = roots[package] / rel
    elif isinstance(entry, str) and entry:
        path = Path(entry) if Path(entry).is_absolute() else REPO_ROOT / entry   # older files: checkout-relative
    else:
        raise InputError(f"scene.json robot.urdf must be a path or {{package, resource}}, got {entry!r}")
    if not path.is_file():
        raise InputError(f"scene.json robot.urdf {entry!r}: no file at {path}")
    return path


def _joint_values(value, key: str) -> dict[str, float]:
    if not isinstance(value, dict):
        raise InputError(f"scene.json {key} must be a dict joint name -> value, got {type(value).__name__}")
    out = {}
    for name, v in value.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise InputError(f"scene.json {key}[{name!r}] must be a finite number, got {v!r}")
        out[str(name)] = float(v)
    return out


def _floats(value, name: str, size: int) -> tuple[float, ...]:
    t = torch.as_tensor(value, dtype=torch.float64).reshape(-1)
    if t.numel() != size:
        raise InputError(f"Scene.{name} must have {size} elements, got shape {tuple(torch.as_tensor(value).shape)}")
    if not torch.isfinite(t).all():
        raise InputError(f"Scene.{name} must be finite, got {t.tolist()}")
    return tuple(t.tolist())


def _unit_quaternion(value, name: str) -> tuple[float, ...]:
    """(x, y, z, w) normalised; refuses one whose norm is not 1 to 1e-6 (a typo, not rounding)."""
    quat = _floats(value, name, 4)
    norm = math.sqrt(sum(c * c for c in quat))
    if abs(norm - 1.0) > 1e-6:
        raise InputError(f"{name} must be a unit quaternion (x, y, z, w), got norm {norm:.6g}")
    return tuple(c / norm for c in quat)


def _auto_name(prim, taken: set[str]) -> str:
    base = type(prim).__name__.lower()
    i = 0
    while f"{base}_{i}" in taken:
        i += 1
    return f"{base}_{i}"


@dataclass(eq=False)
class SceneObject:
    """A dynamic rigid body the robot may touch and pick up (not an obstacle).

    Args:
        parts: name -> ``Box`` or ``Sphere`` in the object's own frame (a compound shape).
        position: (3,) world position of the object frame at the start of every roll-out.
        orientation: (4,) unit quaternion (x, y, z, w) of that frame.
        mass: kg, spread over the parts by volume; friction: Coulomb coefficient.
        no_contact_links: robot links the object does not collide with in the
            simulator (the YuMi palm: its collision spheres over-cover the real
            gripper body in front of which the fingers close).
        rgba: drawing color.
    """

    parts: dict
    position: tuple = (0.0, 0.0, 0.0)
    orientation: tuple = (0.0, 0.0, 0.0, 1.0)
    mass: float = 0.1
    friction: float = 1.0
    no_contact_links: tuple = ()
    rgba: tuple = (0.8, 0.55, 0.3, 1.0)

    def __post_init__(self):
        if not isinstance(self.parts, dict) or not self.parts:
            raise InputError("SceneObject.parts must be a non-empty dict name -> Box or Sphere")
        for name, prim in self.parts.items():
            if not isinstance(prim, PART_TYPES):
                raise InputError(f"SceneObject part {name!r} is a {type(prim).__name__}; supported: Box, Sphere")
        self.position = _floats(self.position, "object position", 3)
        self.orientation = _unit_quaternion(self.orientation, "SceneObject.orientation")
        if not self.mass > 0:
            raise InputError(f"SceneObject.mass must be positive, got {self.mass}")
        if not self.friction >= 0:
            raise InputError(f"SceneObject.friction must be >= 0, got {self.friction}")
        self.mass, self.friction = float(self.mass), float(self.friction)
        self.no_contact_links = tuple(str(n) for n in self.no_contact_links)
        self.rgba = _floats(self.rgba, "object rgba", 4)

    @property
    def rotation(self) -> torch.Tensor:
        """(3,3) object frame -> world."""
        return quaternion_to_matrix(list(self.orientation))

    def to_world(self, x) -> torch.Tensor:
        """Object-frame points x (...,3) in the world frame at the start pose."""
        x = torch.as_tensor(x, dtype=torch.float64)
        return x @ self.rotation.T + torch.tensor(self.position, dtype=torch.float64)

    def world_parts(self) -> dict:
        """The parts as world-frame primitives at the start pose (for geometry checks and drawing)."""
        R, out = self.rotation, {}
        for name, p in self.parts.items():
            if isinstance(p, Box):
                out[name] = Box(self.to_world(p.center), p.half_extents, R @ p.rotation)
            else:
                out[name] = Sphere(self.to_world(p.center), p.radius)
        return out

    def to_dict(self, name: str) -> dict:
        return {"name": name, "position": list(self.position), "orientation": list(self.orientation),
                "mass": self.mass, "friction": self.friction, "no_contact_links": list(self.no_contact_links),
                "rgba": list(self.rgba), "parts": [primitive_to_dict(n, p) for n, p in self.parts.items()]}

    @classmethod
    def from_dict(cls, d: dict) -> "SceneObject":
        if "parts" not in d:
            raise InputError(f"scene.json object {d.get('name', '?')!r} lacks key 'parts'")
        parts = {e["name"]: primitive_from_dict(e) for e in d["parts"]}
        return cls(parts, d.get("position", (0, 0, 0)), d.get("orientation", (0, 0, 0, 1)), d.get("mass", 0.1),
                   d.get("friction", 1.0), tuple(d.get("no_contact_links", ())), d.get("rgba", (0.8, 0.55, 0.3, 1)))


def _off_chain_of(robot) -> dict[str, float]:
    """The off-chain joint values ``robot`` holds (a robot without the attribute: its built-in ones)."""
    pos = getattr(robot, "off_chain_joint_positions", None)
    if pos is None:
        from stess_torch.robot import KNOWN_ROBOTS

        pos = KNOWN_ROBOTS.get(getattr(robot, "name", None), {}).get("off_chain_joint_positions") or {}
    return {str(k): float(v) for k, v in pos.items()}


def _rebuild_keys(robot) -> dict:
    """What rebuilds a robot that is not built in exactly: its q_home and its sphere fit options
    (a built-in robot brings its own)."""
    from dataclasses import asdict

    from stess_torch.robot import KNOWN_ROBOTS

    if getattr(robot, "name", None) in KNOWN_ROBOTS:
        return {}
    out = {}
    if getattr(robot, "q_home", None) is not None:
        out["q_home"] = [float(v) for v in robot.q_home.tolist()]
    if getattr(robot, "sphere_fit", None) is not None:
        out["sphere_fit"] = asdict(robot.sphere_fit)
    return out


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

    def __post_init__(self):
        if not isinstance(self.robot_name, str) or not self.robot_name:
            raise InputError(f"Scene.robot_name must be a non-empty string, got {self.robot_name!r}")
        self.base_position = _floats(self.base_position, "base_position", 3)
        self.base_orientation = _unit_quaternion(self.base_orientation, "Scene.base_orientation")
        self.obstacles = self._named(self.obstacles)
        if self.target is not None:
            self.target = torch.tensor(_floats(self.target, "target", 3), dtype=torch.float64)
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
            self.tcp_offset = _floats(self.tcp_offset, "tcp_offset", 3)
        if self.off_chain_joint_positions is not None:
            self.off_chain_joint_positions = _joint_values(self.off_chain_joint_positions,
                                                           "robot.off_chain_joint_positions")

    @staticmethod
    def _named(obstacles) -> dict:
        if isinstance(obstacles, dict):
            items = list(obstacles.items())
        else:
            items, taken = [], set()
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
                "off_chain_joint_positions": _off_chain_of(robot),
                **_rebuild_keys(robot),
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
    def from_dict(cls, data: dict) -> "Scene":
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
            objects={e.get("name", f"object_{i}"): SceneObject.from_dict(e) for i, e in enumerate(data.get("objects", []))},
            urdf=rob.get("urdf"),
            joint_names=rob.get("joint_names"),
            ee_link=rob.get("ee_link"),
            tcp_offset=rob.get("tcp_offset"),
            off_chain_joint_positions=rob.get("off_chain_joint_positions"),
            q_home=rob.get("q_home"),
            sphere_fit=rob.get("sphere_fit"),
        )

    @classmethod
    def from_json(cls, path) -> "Scene":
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

    def load_robot(self, dtype: torch.dtype = torch.float64) -> "Robot":
        """The robot this scene recorded: same URDF, chain, TCP and off-chain joint values.

        A built-in robot (``KNOWN_ROBOTS``) keeps its own q_home and collision
        spheres; keys an older scene.json lacks fall back to the built-in ones
        (``Robot.load``). Another robot needs its URDF and ``ee_link`` recorded.
        """
        from stess_torch.robot import KNOWN_ROBOTS, Robot

        spec = KNOWN_ROBOTS.get(self.robot_name)
        if spec is None:
            if self.urdf is None or self.ee_link is None:
                raise InputError(f"scene.json: robot {self.robot_name!r} is not built in "
                                 f"({sorted(KNOWN_ROBOTS)}) and needs robot.urdf and robot.ee_link to be rebuilt")
            urdf, extra = resolve_urdf(self.urdf), {"q_home": self.q_home}
            if self.sphere_fit is not None:
                try:
                    extra["sphere_fit"] = FitOptions(**self.sphere_fit)
                except TypeError as e:
                    raise InputError(f"scene.json robot.sphere_fit {self.sphere_fit}: {e}") from None
        else:
            try:
                urdf = resolve_urdf(self.urdf) if self.urdf is not None else spec["urdf"]()
            except InputError:
                if not isinstance(self.urdf, str) or Path(self.urdf).is_absolute():
                    raise
                urdf = spec["urdf"]()   # an older, checkout-relative entry: the installed built-in file
            extra = {"q_home": spec["q_home"], "collision_spheres": spec.get("collision_spheres"),
                     "base_link": spec.get("base_link")}
        ee = self.ee_link or (spec["end_link"] if spec else None)
        if self.tcp_offset is not None:
            tcp = self.tcp_offset
        else:
            tcp = spec.get("tcp_offset", (0, 0, 0)) if spec and ee == spec["end_link"] else (0, 0, 0)
        off = self.off_chain_joint_positions
        if off is None:
            off = spec.get("off_chain_joint_positions") if spec else None
        robot = Robot.from_urdf(urdf, ee, extra.pop("base_link", None), tcp, name=self.robot_name,
                                off_chain_joint_positions=off, dtype=dtype, **extra)
        self.check_robot(robot)
        return robot

    def check_robot(self, robot) -> None:
        """Raise if ``robot`` is not the robot this scene was made (or recorded) for."""
        if robot.name != self.robot_name:
            raise InputError(f"scene is for robot {self.robot_name!r}, got robot {robot.name!r}")
        if self.joint_names is not None and list(self.joint_names) != list(robot.joint_names):
            raise InputError(
                f"scene.json joint_names {list(self.joint_names)} differ from robot.joint_names {list(robot.joint_names)}"
            )
