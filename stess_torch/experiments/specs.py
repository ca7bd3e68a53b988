"""Typed experiment specs: what the builders (``build_reach``, ``build_grasp``) take, and the one
layer that turns a config (a Hydra/OmegaConf node or any mapping) into them.

Build an experiment from plain Python::

    spec = ReachSpec(target=(0.46, -0.20, 0.12), plate=BoxSpec((0.41, -0.26, 0.23), (0.07, 0.07, 0.004), 50.0),
                     kernels=KernelGrid(lower=(0.26, -0.42, 0.02), upper=(0.56, -0.10, 0.44), counts=(5, 5, 5)),
                     avoidance=True)
    setup = build_reach(spec, st.Robot.load("yumi_right"))

or from the config files: ``ReachSpec.from_config(cfg.exp)``. A missing or
malformed value raises ``ConfigError`` naming its key (``exp.plate.center``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError

__all__ = ["BoxSpec", "KernelGrid", "ReachGains", "ReachSpec", "PartSpec", "ObjectSpec", "EnvelopeSpec",
           "GraspGains", "GraspSpec"]


def _get(cfg: Mapping[str, Any], key: str, where: str, default: Any = ..., required: bool = True) -> Any:
    value = cfg.get(key, None) if hasattr(cfg, "get") else None
    if value is None:
        if default is not ...:
            return default
        if required:
            raise ConfigError(f"{where}.{key} is missing")
    return value


def _numbers(value: Any, key: str, where: str, size: int | None) -> tuple[float, ...]:
    """``value`` (the config's ``where.key``) as floats, ``size`` of them when given."""
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}.{key} must be a list of numbers, got {value!r}") from None
    if size is not None and len(out) != size:
        raise ConfigError(f"{where}.{key} must have {size} numbers, got {list(out)}")
    return out


def _floats(cfg: Mapping[str, Any], key: str, where: str, size: int | None) -> tuple[float, ...]:
    """The numbers at ``where.key``; a ConfigError when they are missing."""
    return _numbers(_get(cfg, key, where), key, where, size)


def _optional_floats(cfg: Mapping[str, Any], key: str, where: str, size: int | None) -> tuple[float, ...] | None:
    """The numbers at ``where.key``, None when the key is missing or null."""
    value = _get(cfg, key, where, None)
    return None if value is None else _numbers(value, key, where, size)


# Numbers already checked for their count (``_numbers``' size) as the fixed-size tuples the specs hold.
def _two(v: tuple[float, ...]) -> tuple[float, float]:
    a, b = v
    return a, b


def _three(v: tuple[float, ...]) -> tuple[float, float, float]:
    x, y, z = v
    return x, y, z


@dataclass(frozen=True)
class BoxSpec:
    """A box obstacle: centre and half extents (m), yawed about the vertical by ``yaw_deg``."""

    center: tuple[float, float, float]
    half_extents: tuple[float, float, float]
    yaw_deg: float = 0.0

    @classmethod
    def from_config(cls, cfg: Mapping, where: str) -> BoxSpec:
        return cls(_three(_floats(cfg, "center", where, 3)), _three(_floats(cfg, "half_extents", where, 3)),
                   float(_get(cfg, "yaw_deg", where, 0.0)))


@dataclass(frozen=True)
class KernelGrid:
    """RBF kernel centres on a grid over [lower, upper]: ``counts`` per axis, or the grid nearest ``count``."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    counts: tuple[int, ...] | None = None
    count: int | None = None

    @classmethod
    def from_config(cls, cfg: Mapping, where: str = "exp.kernels") -> KernelGrid:
        counts = _get(cfg, "counts", where, None)
        count = _get(cfg, "count", where, None)
        if counts is None and count is None:
            raise ConfigError(f"{where} needs counts (per axis) or count")
        return cls(_floats(cfg, "lower", where, None), _floats(cfg, "upper", where, None),
                   None if counts is None else tuple(int(c) for c in counts), None if count is None else int(count))


@dataclass(frozen=True)
class ReachGains:
    """First-order gains λ of the reach hierarchy's levels (1/s)."""

    joint_limits: float = 5.0
    avoidance: float = 5.0
    projection: float = 5.0


@dataclass(frozen=True)
class ReachSpec:
    """A reaching experiment (Exp 1-3): target, plate, kernel layout and which levels sit above the movement.

    avoidance: arm–plate clearance (Exp 2); projection: the end-effector kept on the
    vertical plane through start and target, the movement learned in its 2-D
    coordinates (Exp 3; ``kernels`` are then plane coordinates relative to the start).
    """

    target: tuple[float, float, float]
    plate: BoxSpec
    kernels: KernelGrid
    avoidance: bool = False
    projection: bool = False
    start_q: tuple[float, ...] | None = None
    joint_margin: float = 0.05
    clearance_margin: float = 0.01
    clearance_rows: int | None = None
    gains: ReachGains = field(default_factory=ReachGains)
    # The arm the geometry above is written for (None: absolute, any arm takes it as it is).
    # Another arm gets it moved to its own home end-effector and scaled by its reach (build_reach).
    geometry_robot: str | None = None
    self_collision: bool = False       # a self-clearance level under the joint limits (tasks/self_collision.py)

    @classmethod
    def from_config(cls, exp: Mapping) -> ReachSpec:
        g = _get(exp, "gains", "exp", {})
        gains = ReachGains(**{k: float(g[k]) for k in ("joint_limits", "avoidance", "projection") if k in g})
        rows = _get(exp, "clearance_rows", "exp", None)
        return cls(_three(_floats(exp, "target", "exp", 3)),
                   BoxSpec.from_config(_get(exp, "plate", "exp"), "exp.plate"),
                   KernelGrid.from_config(_get(exp, "kernels", "exp")), bool(_get(exp, "avoidance", "exp", False)),
                   bool(_get(exp, "projection", "exp", False)), _optional_floats(exp, "start_q", "exp", None),
                   float(_get(exp, "joint_margin", "exp", 0.05)), float(_get(exp, "clearance_margin", "exp", 0.01)),
                   None if rows is None else int(rows), gains,
                   None if _get(exp, "geometry_robot", "exp", None) is None else str(exp["geometry_robot"]),
                   bool(_get(exp, "self_collision", "exp", False)))


@dataclass(frozen=True)
class PartSpec:
    """One rigid part of a grasped object, in the object frame: a box (half_extents) or a sphere (radius)."""

    type: str
    center: tuple[float, float, float]
    half_extents: tuple[float, float, float] | None = None
    radius: float | None = None


@dataclass(frozen=True)
class ObjectSpec:
    """The object to grasp: its parts, pose on the table, physics, and the principal axis v of eq. 9."""

    name: str
    parts: dict[str, PartSpec]
    position: tuple[float, float, float]
    principal_point: tuple[float, float, float]
    principal_direction: tuple[float, float, float]
    yaw_deg: float = 0.0
    mass: float = 0.1
    friction: float = 1.0
    no_contact_links: tuple[str, ...] = ()
    rgba: tuple[float, float, float, float] = (0.8, 0.55, 0.3, 1.0)

    @classmethod
    def from_config(cls, cfg: Mapping, where: str = "exp.object") -> ObjectSpec:
        raw = _get(cfg, "parts", where)
        if not raw:
            raise ConfigError(f"{where}.parts is missing: name -> {{type: box|sphere, center, half_extents|radius}}")
        parts = {}
        for name, p in raw.items():
            w = f"{where}.parts.{name}"
            kind = p.get("type")
            if kind == "box":
                parts[str(name)] = PartSpec("box", _three(_floats(p, "center", w, 3)),
                                            half_extents=_three(_floats(p, "half_extents", w, 3)))
            elif kind == "sphere":
                parts[str(name)] = PartSpec("sphere", _three(_floats(p, "center", w, 3)),
                                            radius=float(_get(p, "radius", w)))
            else:
                raise ConfigError(f"{w}.type must be 'box' or 'sphere', got {kind!r}")
        axis = _get(cfg, "principal_axis", where)
        r, g, b, a = _numbers(_get(cfg, "rgba", where, (0.8, 0.55, 0.3, 1.0)), "rgba", where, 4)
        return cls(str(_get(cfg, "name", where)), parts, _three(_floats(cfg, "position", where, 3)),
                   _three(_floats(axis, "point", f"{where}.principal_axis", 3)),
                   _three(_floats(axis, "direction", f"{where}.principal_axis", 3)),
                   float(_get(cfg, "yaw_deg", where, 0.0)),
                   float(_get(cfg, "mass", where)), float(_get(cfg, "friction", where)),
                   tuple(str(s) for s in _get(cfg, "no_contact_links", where, ())), (r, g, b, a))


@dataclass(frozen=True)
class EnvelopeSpec:
    """The grasp envelope (paper Fig. 6): outer cylinder of the roll-out, inner one to close in,
    the gripper axes to align, and one plane (``plane_height``: box) or two (``planes``: toy)."""

    outer_radius: float
    inner_radius: float
    vertical_axis: tuple[float, float, float]
    approach_axis: tuple[float, float, float]
    plane_height: float | None = None
    planes: tuple[float, float] | None = None
    axis_point: tuple[float, float, float] | None = None   # object frame; None: the object's origin
    hemisphere_deg: float = 60.0

    def __post_init__(self):
        if (self.plane_height is None) == (self.planes is None):
            raise ConfigError("exp.envelope needs exactly one of plane_height (one plane: box) or planes "
                              "[lower, upper] (toy)")
        if not self.outer_radius > self.inner_radius > 0:
            raise ConfigError(f"exp.envelope: need outer_radius > inner_radius > 0, got {self.outer_radius}, "
                              f"{self.inner_radius}")

    @property
    def axial(self) -> bool:
        """A 2-D search (around and along the cylinder: the toy) rather than 1-D (around it: the box)."""
        return self.planes is not None

    def heights(self) -> tuple[float, float]:
        """(lower, upper) height of the plane(s) the gripper point stays between; the one plane's twice."""
        if self.planes is not None:
            return float(self.planes[0]), float(self.planes[1])
        if self.plane_height is None:   # __post_init__ refuses such a spec: not reached
            raise ConfigError("exp.envelope has neither plane_height nor planes")
        h = float(self.plane_height)
        return h, h

    @classmethod
    def from_config(cls, cfg: Mapping, where: str = "exp.envelope") -> EnvelopeSpec:
        planes = _optional_floats(cfg, "planes", where, 2)
        height = _get(cfg, "plane_height", where, None)
        point = _optional_floats(cfg, "axis_point", where, 3)
        return cls(float(_get(cfg, "outer_radius", where)), float(_get(cfg, "inner_radius", where)),
                   _three(_floats(cfg, "vertical_axis", where, 3)), _three(_floats(cfg, "approach_axis", where, 3)),
                   None if height is None else float(height), None if planes is None else _two(planes),
                   None if point is None else _three(point),
                   float(_get(cfg, "hemisphere_deg", where, 60.0)))


@dataclass(frozen=True)
class GraspGains:
    joint_limits: float = 5.0
    avoidance: float = 5.0
    envelope: float = 4.0


@dataclass(frozen=True)
class GraspSpec:
    """A grasping experiment (sec. III-B): table, object, envelope and the kernels on the outer cylinder."""

    table: BoxSpec
    object: ObjectSpec
    envelope: EnvelopeSpec
    kernel_counts: tuple[int, ...]       # [n_angle] (box) or [n_angle, n_height] (toy)
    kernel_angle_deg: tuple[float, float]
    start_q: tuple[float, ...] | None = None
    joint_margin: float = 0.05
    clearance_margin: float = 0.01
    clearance_rows: int | None = None
    gains: GraspGains = field(default_factory=GraspGains)

    @classmethod
    def from_config(cls, exp: Mapping) -> GraspSpec:
        g = _get(exp, "gains", "exp", {})
        gains = GraspGains(**{k: float(g[k]) for k in ("joint_limits", "avoidance", "envelope") if k in g})
        k = _get(exp, "kernels", "exp")
        rows = _get(exp, "clearance_rows", "exp", None)
        return cls(BoxSpec.from_config(_get(exp, "table", "exp"), "exp.table"),
                   ObjectSpec.from_config(_get(exp, "object", "exp")),
                   EnvelopeSpec.from_config(_get(exp, "envelope", "exp")),
                   tuple(int(c) for c in _get(k, "counts", "exp.kernels")),
                   _two(_floats(k, "angle_deg", "exp.kernels", 2)), _optional_floats(exp, "start_q", "exp", None),
                   float(_get(exp, "joint_margin", "exp", 0.05)), float(_get(exp, "clearance_margin", "exp", 0.01)),
                   None if rows is None else int(rows), gains)
