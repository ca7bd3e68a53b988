"""The robot a scene records and rebuilds: its URDF by package and resource, chain, off-chain joint values.

scene.json names the URDF by package and resource so that it resolves after a
wheel install (``urdf_entry``, ``resolve_urdf``); ``load_robot`` rebuilds the
robot from what the file recorded and ``check_robot`` refuses another one.
"""

from __future__ import annotations

import hashlib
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
    built_in: bool | None
    package_dirs: list[str] | None
    urdf_sha256: str | None

__all__ = ["RecordedRobot", "REPO_ROOT", "urdf_entry", "resolve_urdf", "file_sha256", "off_chain_of", "rebuild_keys",
           "load_robot", "check_robot", "check_config"]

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


def file_sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes (hex): what identifies a URDF beyond its path."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def off_chain_of(robot: object) -> dict[str, float]:
    """The off-chain joint values ``robot`` holds (a robot without the attribute: its built-in ones)."""
    pos = getattr(robot, "off_chain_joint_positions", None)
    if pos is None:
        from stess_torch.robot import KNOWN_ROBOTS

        name = getattr(robot, "name", None)
        spec = KNOWN_ROBOTS.get(name, {}) if isinstance(name, str) else {}
        pos = spec.get("off_chain_joint_positions") or {}
    return {str(k): float(v) for k, v in pos.items()}


def _is_built_in(robot: object) -> bool:
    """Whether ``robot`` is the built-in robot of its name: its URDF and q_home (``robot=urdf`` on
    pybullet_data's panda.urdf is named "panda" too, and has neither)."""
    from stess_torch.robot import KNOWN_ROBOTS

    spec = KNOWN_ROBOTS.get(str(getattr(robot, "name", "")))
    if spec is None:
        return False
    if not getattr(robot, "home_given", True) or getattr(robot, "package_dirs", None):
        return False
    same_file = Path(getattr(robot, "urdf_path", spec["urdf"]())).resolve() == Path(spec["urdf"]()).resolve()
    q_home = getattr(robot, "q_home", None)
    return same_file and (q_home is None or q_home.tolist() == torch.tensor(spec["q_home"], dtype=torch.float64)
                          .tolist())


def rebuild_keys(robot: object) -> dict[str, Any]:
    """What rebuilds a robot that is not built in exactly: ``built_in: false``, its URDF's SHA-256, its
    q_home (null: none was given, the experiment chooses the start again), its sphere fit options and
    package folders (a built-in robot brings its own: none of these keys)."""
    from dataclasses import asdict

    if _is_built_in(robot):
        return {}
    out: dict[str, Any] = {"built_in": False}
    urdf_path, q_home = getattr(robot, "urdf_path", None), getattr(robot, "q_home", None)
    sphere_fit, package_dirs = getattr(robot, "sphere_fit", None), getattr(robot, "package_dirs", ())
    if urdf_path is not None and Path(urdf_path).is_file():
        out["urdf_sha256"] = file_sha256(urdf_path)
    if q_home is not None:
        out["q_home"] = [float(v) for v in q_home.tolist()] if getattr(robot, "home_given", True) else None
    if sphere_fit is not None:
        out["sphere_fit"] = asdict(sphere_fit)
    if package_dirs:
        out["package_dirs"] = [str(d) for d in package_dirs]
    return out


def load_robot(scene: RecordedRobot, dtype: torch.dtype = torch.float64) -> Robot:
    """The robot this scene recorded: same URDF, chain, TCP and off-chain joint values.

    A built-in robot (``KNOWN_ROBOTS``) keeps its own q_home and collision
    spheres; keys an older scene.json lacks fall back to the built-in ones
    (``Robot.load``). Another robot needs its URDF and ``ee_link`` recorded.
    """
    from stess_torch.robot import KNOWN_ROBOTS, Robot
    from stess_torch.robot.spheres import FitOptions

    spec = KNOWN_ROBOTS.get(scene.robot_name) if getattr(scene, "built_in", None) is not False else None
    # Robot.from_urdf's defaults (None) where the scene or the built-in table gives nothing
    base_link: str | None = None
    collision_spheres: SphereSpec | None = None
    sphere_fit: FitOptions | None = None
    package_dirs: list[str] = []
    if spec is None:
        if scene.urdf is None or scene.ee_link is None:
            raise InputError(f"scene.json: robot {scene.robot_name!r} is not built in "
                             f"({sorted(KNOWN_ROBOTS)}) and needs robot.urdf and robot.ee_link to be rebuilt")
        urdf, q_home = resolve_urdf(scene.urdf), scene.q_home
        package_dirs = list(getattr(scene, "package_dirs", None) or ())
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
                            sphere_fit=sphere_fit, package_dirs=package_dirs, dtype=dtype)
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


def check_config(scene: RecordedRobot, cfg_robot) -> None:
    """Raise if the run's ``robot`` config is not the robot this scene recorded: the same name, or for
    ``robot=urdf`` (the robot is named after its URDF, not "urdf") the same URDF file, unchanged since
    the run where scene.json has its SHA-256, the same end link and TCP offset."""
    urdf = cfg_robot.get("urdf") if hasattr(cfg_robot, "get") else None
    if urdf is None:
        if scene.robot_name != cfg_robot.name:
            raise InputError(f"scene.json is for robot {scene.robot_name!r}, the run's config for {cfg_robot.name!r}")
        return
    if scene.urdf is None:
        raise InputError(f"scene.json records no URDF; the run's config has robot.urdf={urdf!r}")
    recorded, configured = resolve_urdf(scene.urdf).resolve(), Path(str(urdf)).resolve()
    if recorded != configured:
        raise InputError(f"scene.json is for the URDF {recorded}, the run's config for robot.urdf={configured}")
    digest = getattr(scene, "urdf_sha256", None)
    if digest is not None and file_sha256(recorded) != digest:
        raise InputError(f"robot.urdf={recorded} has changed since the run (scene.json records SHA-256 "
                         f"{digest[:12]}..., the file now {file_sha256(recorded)[:12]}...)")
    end = cfg_robot.get("ee_link") or cfg_robot.get("end_link")
    if end is not None and scene.ee_link is not None and str(end) != scene.ee_link:
        raise InputError(f"scene.json's end link is {scene.ee_link!r}, the run's config's {str(end)!r} "
                         "(robot.end_link / robot.ee_link)")
    tcp = cfg_robot.get("tcp_offset")
    tcp = None if tcp is None else [float(v) for v in tcp]
    if tcp is not None and scene.tcp_offset is not None and tcp != [float(v) for v in scene.tcp_offset]:
        raise InputError(f"scene.json's TCP offset is {list(scene.tcp_offset)}, the run's config's "
                         f"robot.tcp_offset={tcp}")
