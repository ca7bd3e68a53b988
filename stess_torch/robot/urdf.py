"""URDF reading: one reader for every caller, the joints with their exact offsets, the chain quietly.

``read_urdf`` is the only place a URDF file is parsed. It reads bytes (so that an XML declaration
with an encoding, what xacro writes, parses), drops the elements no kinematic chain uses
(``<transmission>``, ``<gazebo>``: pytorch-kinematics' parser fails on some of their contents),
and keeps the package folders that ``package://`` mesh URIs resolve in (``resolve_uri``).
pytorch-kinematics builds the chain from the cleaned tree, re-serialized; we keep our own parse
of the joints (type, origin, axis, limits, velocity) because the chain rounds the origins and
drops what the limits and the off-chain joints (fingers) need.
"""

from __future__ import annotations

import math
import os
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytorch_kinematics as pk
import torch

from ..errors import InputError, UrdfError

__all__ = ["UrdfFile", "UrdfJoint", "read_urdf", "resolve_uri", "parse_urdf", "build_chain_quietly",
           "use_exact_offsets", "joint_transform", "attribute", "vector3"]

# A point or direction as three floats (m, rad)
Vector3 = tuple[float, float, float]

# Elements that describe actuators and a simulator's plugins, never the chain or its geometry.
_UNUSED_TAGS = ("transmission", "gazebo")


@dataclass(frozen=True, eq=False)
class UrdfFile:
    """A parsed URDF: its absolute ``path``, the cleaned tree (``root``, a ``<robot>``; do not modify it)
    and the folders its ``package://`` URIs may name (``package_dirs``)."""

    path: Path
    root: ET.Element
    package_dirs: tuple[Path, ...] = field(default=())

    @property
    def name(self) -> str:
        """The robot's own name (``<robot name=...>``), else the file's stem."""
        return self.root.get("name") or self.path.stem

    @property
    def text(self) -> str:
        """The cleaned tree as a string: what pytorch-kinematics is given."""
        return ET.tostring(self.root, encoding="unicode")

    def links(self) -> list[ET.Element]:
        return self.root.findall("link")

    def resolve(self, filename: str) -> Path | None:
        """A mesh filename of this URDF as a file (see :func:`resolve_uri`), or None."""
        return resolve_uri(filename, self.path, self.package_dirs)


def read_urdf(path: str | Path, package_dirs: Sequence[str | Path] = ()) -> UrdfFile:
    """Parse the URDF at ``path`` from its bytes; a :class:`UrdfError` naming the file when it cannot.

    ``package_dirs``: folders ``package://PKG/...`` URIs are looked up in first (a folder named PKG,
    or one holding a folder PKG), before the URDF's ancestors and ``ROS_PACKAGE_PATH``.
    """
    path = Path(path).resolve()
    try:
        data = path.read_bytes()
    except OSError as e:
        raise UrdfError(f"cannot read URDF {path}: {e.strerror or e}") from None
    try:
        root = ET.fromstring(data)
    except ET.ParseError as e:
        raise UrdfError(f"{path}: not well-formed XML: {e}") from None
    if root.tag != "robot":
        raise UrdfError(f"{path}: the root element is <{root.tag}>, a URDF's is <robot>")
    for tag in _UNUSED_TAGS:
        for el in root.findall(tag):
            root.remove(el)
    return UrdfFile(path, root, tuple(Path(d).expanduser().resolve() for d in package_dirs))


def resolve_uri(filename: str, urdf_path: Path, package_dirs: Sequence[Path] = ()) -> Path | None:
    """A URDF mesh filename (``package://PKG/rest``, ``file://...``, relative or absolute) as a file, or None.

    ``package://PKG/rest`` is looked up, in this order: in ``package_dirs`` (a folder named PKG, or one
    holding PKG); beside the URDF and in its ancestors (PKG/rest there, or rest: the URDF inside
    PKG); in the folders of ``ROS_PACKAGE_PATH`` as in ``package_dirs``.
    """
    if filename.startswith("file://"):
        p = Path(filename[len("file://"):])
        return p if p.is_file() else None
    base = Path(urdf_path).parent
    if not filename.startswith("package://"):
        p = Path(filename) if Path(filename).is_absolute() else base / filename
        return p if p.is_file() else None
    rest = Path(filename[len("package://"):])
    if not rest.parts:
        return None
    package, inner = rest.parts[0], Path(*rest.parts[1:]) if len(rest.parts) > 1 else Path()

    def in_roots(roots: Sequence[Path]) -> Path | None:
        for root in roots:
            for p in ([root / inner] if root.name == package else []) + [root / rest]:
                if p.is_file():
                    return p
        return None

    found = in_roots(package_dirs)
    if found is not None:
        return found
    tails = [rest] + ([inner] if len(rest.parts) > 1 else [])
    for d in [base, *base.parents]:
        for tail in tails:
            if (d / tail).is_file():
                return d / tail
    return in_roots([Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p])


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    type: str
    parent: str
    child: str
    xyz: Vector3
    rpy: Vector3
    axis: Vector3
    lower: float
    upper: float
    velocity: float


def attribute(element: ET.Element, key: str, where: str) -> str:
    """The ``key`` attribute of a URDF element; ``InputError`` naming ``where`` and the element where it has none."""
    value = element.get(key)
    if value is None:
        raise InputError(f"{where}: a <{element.tag}> without the {key!r} attribute")
    return value


def vector3(text: str | None, default: Vector3, where: str) -> Vector3:
    """Three numbers of a URDF attribute (``xyz``, ``rpy``), ``default`` where it is absent or empty."""
    if not text:
        return default
    values = [float(v) for v in text.split()]
    if len(values) != 3:
        raise InputError(f"{where}: expected 3 numbers, got {text!r}")
    return values[0], values[1], values[2]


def _element(el: ET.Element) -> str:
    return f"<{el.tag}" + (f" name={el.get('name')!r}>" if el.get("name") is not None else ">")


def _link_of(el: ET.Element, tag: str) -> str:
    sub = el.find(tag)
    link = sub.get("link") if sub is not None else None
    if not link:
        raise ValueError(f"no <{tag} link=...>")
    return link


def parse_urdf(urdf: UrdfFile | str) -> tuple[dict[str, UrdfJoint], dict[str, list[tuple[Vector3, float]]]]:
    """Joints by child link name, and the sphere collisions of every link.

    A malformed joint or sphere, or a joint whose lower limit exceeds its upper one, is a
    :class:`UrdfError` naming the file and the element.
    """
    if isinstance(urdf, str):
        try:
            root, where = ET.fromstring(urdf.encode()), "URDF"
        except ET.ParseError as e:
            raise UrdfError(f"URDF: not well-formed XML: {e}") from None
    else:
        root, where = urdf.root, str(urdf.path)
    joints: dict[str, UrdfJoint] = {}
    for j in root.findall("joint"):
        try:
            origin, axis, limit = j.find("origin"), j.find("axis"), j.find("limit")
            jtype = j.get("type") or ""
            unbounded = jtype == "continuous" or limit is None
            joint = UrdfJoint(
                name=j.get("name") or "", type=jtype, parent=_link_of(j, "parent"), child=_link_of(j, "child"),
                xyz=vector3(origin.get("xyz") if origin is not None else None, (0, 0, 0), "origin xyz"),
                rpy=vector3(origin.get("rpy") if origin is not None else None, (0, 0, 0), "origin rpy"),
                axis=vector3(axis.get("xyz") if axis is not None else None, (1, 0, 0), "axis xyz"),
                lower=-math.inf if unbounded or limit is None else float(limit.get("lower", 0.0)),
                upper=math.inf if unbounded or limit is None else float(limit.get("upper", 0.0)),
                velocity=math.inf if limit is None else float(limit.get("velocity") or "inf"),
            )
        except (ValueError, TypeError, InputError) as e:
            raise UrdfError(f"{where}: malformed {_element(j)}: {e}") from None
        if joint.lower > joint.upper:
            raise UrdfError(f"{where}: joint {joint.name!r} has lower limit {joint.lower} > upper limit {joint.upper}; "
                            f"fix that joint's <limit lower=... upper=...>")
        joints[joint.child] = joint
    spheres: dict[str, list[tuple[Vector3, float]]] = {}
    for link in root.findall("link"):
        for col in link.findall("collision"):
            sphere = col.find("geometry/sphere")
            if sphere is None:
                continue
            origin = col.find("origin")
            try:
                center = vector3(origin.get("xyz") if origin is not None else None, (0, 0, 0), "origin xyz")
                radius = float(sphere.get("radius") or "nan")
                if not radius > 0:
                    raise ValueError(f"radius {sphere.get('radius')!r} is not a positive number")
            except (ValueError, TypeError, InputError) as e:
                raise UrdfError(f"{where}: malformed <sphere> collision of {_element(link)}: {e}") from None
            spheres.setdefault(link.get("name") or "", []).append((center, radius))
    return joints, spheres


def build_chain_quietly(urdf: UrdfFile | str) -> pk.Chain:
    """pk.build_chain_from_urdf, without its stderr notes on tags it does not model (material, contact).

    Given a :class:`UrdfFile`, the chain is built from its cleaned tree and a failure of
    pytorch-kinematics' parser is a :class:`UrdfError` naming the file.
    """
    text, where = (urdf, "URDF") if isinstance(urdf, str) else (urdf.text, str(urdf.path))
    try:
        from pytorch_kinematics.urdf_parser_py.xml_reflection import core
    except ImportError:  # another pytorch-kinematics layout: let it print
        return _build_chain(text, where)
    notes: list[str] = []
    previous, core.on_error = core.on_error, notes.append
    try:
        chain = _build_chain(text, where)
    finally:
        core.on_error = previous
    for note in notes:
        if not note.startswith("Unknown tag"):
            warnings.warn(f"URDF parser: {where}: {note}", stacklevel=3)
    return chain


def _build_chain(text: str, where: str) -> pk.Chain:
    try:
        return pk.build_chain_from_urdf(text)
    except Exception as e:  # its parser raises whatever the bad value gives (ValueError, KeyError, AttributeError)
        raise UrdfError(f"{where}: pytorch-kinematics cannot build a chain from it: {type(e).__name__}: {e}") from e


def use_exact_offsets(chain: pk.SerialChain, joints: Mapping[str, UrdfJoint]) -> None:
    """Give the chain float64-exact joint offsets.

    pytorch-kinematics 0.10 turns URDF origins into float32 transforms before any
    ``.to(float64)``, which leaves ~1e-8 m errors (0.1 m reads 0.10000000149). Its FK
    multiplies ``_static_offsets`` (link offset @ joint offset per frame); we rebuild
    those from the URDF in float64 where the link has no offset of its own (always, for
    URDF). If this pk version lays the chain out differently, keep its values.
    """
    static = getattr(chain, "_static_offsets", None)
    if static is None or static.shape != (len(chain.frame_to_idx), 4, 4):
        return
    exact = static.clone()
    eye = torch.eye(4, dtype=static.dtype, device=static.device)
    for name, f in chain.frame_to_idx.items():
        link_offset = chain.link_offsets[f]
        if f == 0 or name not in joints or (link_offset is not None and not torch.equal(link_offset[0], eye)):
            continue                              # root: identity by construction
        exact[f] = joint_transform(joints[name], 0.0).to(exact)
    chain._static_offsets = exact


def joint_transform(j: UrdfJoint, value: float) -> torch.Tensor:
    """(4,4) float64 transform parent link -> child link of a URDF joint at ``value``."""
    r, p, y = j.rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    T = torch.eye(4, dtype=torch.float64)
    # URDF rpy: fixed-axis roll, pitch, yaw, i.e. R = Rz(y) Ry(p) Rx(r)
    T[:3, :3] = torch.tensor([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                              [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                              [-sp, cp * sr, cp * cr]], dtype=torch.float64)
    T[:3, 3] = torch.tensor(j.xyz, dtype=torch.float64)
    axis = torch.tensor(j.axis, dtype=torch.float64)
    axis = axis / axis.norm()
    motion = torch.eye(4, dtype=torch.float64)
    if j.type in ("revolute", "continuous") and value != 0.0:
        K = torch.tensor([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]], dtype=torch.float64)
        motion[:3, :3] += math.sin(value) * K + (1 - math.cos(value)) * K @ K
    elif j.type == "prismatic":
        motion[:3, 3] = value * axis
    return T @ motion
