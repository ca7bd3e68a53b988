"""The robot a scene records and rebuilds: its URDF by package and resource, chain, off-chain joint values.

scene.json names the URDF by package and resource so that it resolves after a
wheel install (``urdf_entry``, ``resolve_urdf``); ``load_robot`` rebuilds the
robot from what the file recorded and ``check_robot`` refuses another one.
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any, Protocol

import torch

from ..errors import InputError

if TYPE_CHECKING:   # the robot package is imported lazily: building a Scene needs no URDF machinery
    from stess_torch.robot import Robot
    from stess_torch.robot.collision import SphereSpec


class RecordedRobot(Protocol):
    """What a scene records of its robot (``Scene``'s fields; named here, so this module needs no import of
    the scene module, which imports it)."""

    robot_name: str
    urdf: str | dict | None
    joint_names: list[str] | None
    ee_link: str | None
    tcp_offset: tuple | None
    off_chain_joint_positions: dict[str, float] | None
    q_home: list[float] | None
    sphere_fit: dict | None


__all__ = ["RecordedRobot", "REPO_ROOT", "urdf_entry", "resolve_urdf", "off_chain_of", "rebuild_keys", "load_robot",
           "check_robot"]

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


def off_chain_of(robot: object) -> dict[str, float]:
    """The off-chain joint values ``robot`` holds (a robot without the attribute: its built-in ones)."""
    pos = getattr(robot, "off_chain_joint_positions", None)
    if pos is None:
        from stess_torch.robot import KNOWN_ROBOTS

        name = getattr(robot, "name", None)
        spec = KNOWN_ROBOTS.get(name, {}) if isinstance(name, str) else {}
        pos = spec.get("off_chain_joint_positions") or {}
    return {str(k): float(v) for k, v in pos.items()}


def rebuild_keys(robot: object) -> dict[str, list[float] | dict[str, Any]]:
    """What rebuilds a robot that is not built in exactly: its q_home and its sphere fit options
    (a built-in robot brings its own)."""
    from dataclasses import asdict

    from stess_torch.robot import KNOWN_ROBOTS

    if getattr(robot, "name", None) in KNOWN_ROBOTS:
        return {}
    out: dict[str, list[float] | dict[str, Any]] = {}
    q_home, sphere_fit = getattr(robot, "q_home", None), getattr(robot, "sphere_fit", None)
    if q_home is not None:
        out["q_home"] = [float(v) for v in q_home.tolist()]
    if sphere_fit is not None:
        out["sphere_fit"] = asdict(sphere_fit)
    return out


def load_robot(scene: RecordedRobot, dtype: torch.dtype = torch.float64) -> Robot:
    """The robot this scene recorded: same URDF, chain, TCP and off-chain joint values.

    A built-in robot (``KNOWN_ROBOTS``) keeps its own q_home and collision
    spheres; keys an older scene.json lacks fall back to the built-in ones
    (``Robot.load``). Another robot needs its URDF and ``ee_link`` recorded.
    """
    from stess_torch.robot import KNOWN_ROBOTS, Robot
    from stess_torch.robot.spheres import FitOptions

    spec = KNOWN_ROBOTS.get(scene.robot_name)
    # Robot.from_urdf's defaults (None) where the scene or the built-in table gives nothing
    base_link: str | None = None
    collision_spheres: SphereSpec | None = None
    sphere_fit: FitOptions | None = None
    if spec is None:
        if scene.urdf is None or scene.ee_link is None:
            raise InputError(f"scene.json: robot {scene.robot_name!r} is not built in "
                             f"({sorted(KNOWN_ROBOTS)}) and needs robot.urdf and robot.ee_link to be rebuilt")
        urdf, q_home = resolve_urdf(scene.urdf), scene.q_home
        if scene.sphere_fit is not None:
            try:
                sphere_fit = FitOptions(**scene.sphere_fit)
            except TypeError as e:
                raise InputError(f"scene.json robot.sphere_fit {scene.sphere_fit}: {e}") from None
    else:
        try:
            urdf = resolve_urdf(scene.urdf) if scene.urdf is not None else spec["urdf"]()
        except InputError:
            if not isinstance(scene.urdf, str) or Path(scene.urdf).is_absolute():
                raise
            urdf = spec["urdf"]()   # an older, checkout-relative entry: the installed built-in file
        q_home, collision_spheres, base_link = spec["q_home"], spec.get("collision_spheres"), spec.get("base_link")
    ee = scene.ee_link or (spec["end_link"] if spec else None)
    if ee is None:   # an empty robot.ee_link of a robot not built in (None is refused above)
        raise InputError(f"scene.json: robot {scene.robot_name!r} records no robot.ee_link")
    if scene.tcp_offset is not None:
        tcp = scene.tcp_offset
    else:
        tcp = spec.get("tcp_offset", (0, 0, 0)) if spec and ee == spec["end_link"] else (0, 0, 0)
    off = scene.off_chain_joint_positions
    if off is None:
        off = spec.get("off_chain_joint_positions") if spec else None
    robot = Robot.from_urdf(urdf, ee, base_link, tcp, name=scene.robot_name, q_home=q_home,
                            collision_spheres=collision_spheres, off_chain_joint_positions=off,
                            sphere_fit=sphere_fit, dtype=dtype)
    check_robot(scene, robot)
    return robot


def check_robot(scene: RecordedRobot, robot: Robot) -> None:
    """Raise if ``robot`` is not the robot this scene was made (or recorded) for."""
    if robot.name != scene.robot_name:
        raise InputError(f"scene is for robot {scene.robot_name!r}, got robot {robot.name!r}")
    if scene.joint_names is not None and list(scene.joint_names) != list(robot.joint_names):
        raise InputError(
            f"scene.json joint_names {list(scene.joint_names)} differ from robot.joint_names {list(robot.joint_names)}"
        )
