"""URDF reading the robot model needs beyond pytorch-kinematics: joints with their exact offsets, quietly.

pytorch-kinematics builds the chain; we keep our own parse of the joints (type,
origin, axis, limits, velocity) because the chain rounds the origins and drops
what the limits and the off-chain joints (fingers) need.
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass

import pytorch_kinematics as pk
import torch

from ..errors import InputError

__all__ = ["UrdfJoint", "parse_urdf", "build_chain_quietly", "use_exact_offsets", "joint_transform", "attribute",
           "vector3"]

# A point or direction as three floats (m, rad)
Vector3 = tuple[float, float, float]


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


def _child(element: ET.Element, tag: str, where: str) -> ET.Element:
    """The ``tag`` child of a URDF element; ``InputError`` naming ``where`` where it has none."""
    found = element.find(tag)
    if found is None:
        raise InputError(f"{where}: a <{element.tag}> without <{tag}>")
    return found


def vector3(text: str | None, default: Vector3, where: str) -> Vector3:
    """Three numbers of a URDF attribute (``xyz``, ``rpy``), ``default`` where it is absent or empty."""
    if not text:
        return default
    values = [float(v) for v in text.split()]
    if len(values) != 3:
        raise InputError(f"{where}: expected 3 numbers, got {text!r}")
    return values[0], values[1], values[2]


def _origin_attribute(element: ET.Element, key: str) -> str | None:
    origin = element.find("origin")
    return origin.get(key) if origin is not None else None


def parse_urdf(text: str) -> tuple[dict[str, UrdfJoint], dict[str, list[tuple[Vector3, float]]]]:
    """Joints by child link name, and the sphere collisions of every link."""
    root = ET.fromstring(text)
    joints: dict[str, UrdfJoint] = {}
    for j in root.findall("joint"):
        name = attribute(j, "name", "URDF")
        where = f"URDF joint {name!r}"
        axis, limit = j.find("axis"), j.find("limit")
        jtype = attribute(j, "type", where)
        unbounded = jtype == "continuous"
        velocity = None if limit is None else limit.get("velocity")
        child = attribute(_child(j, "child", where), "link", where)
        joints[child] = UrdfJoint(
            name=name, type=jtype,
            parent=attribute(_child(j, "parent", where), "link", where), child=child,
            xyz=vector3(_origin_attribute(j, "xyz"), (0, 0, 0), f"{where}: origin xyz"),
            rpy=vector3(_origin_attribute(j, "rpy"), (0, 0, 0), f"{where}: origin rpy"),
            axis=vector3(axis.get("xyz") if axis is not None else None, (1, 0, 0), f"{where}: axis xyz"),
            lower=-math.inf if unbounded or limit is None else float(limit.get("lower", 0.0)),
            upper=math.inf if unbounded or limit is None else float(limit.get("upper", 0.0)),
            velocity=math.inf if velocity is None else float(velocity),
        )
    spheres: dict[str, list[tuple[Vector3, float]]] = {}
    for link in root.findall("link"):
        for col in link.findall("collision"):
            sphere = col.find("geometry/sphere")
            if sphere is None:
                continue
            link_name = attribute(link, "name", "URDF")
            where = f"URDF link {link_name!r}: sphere collision"
            center = vector3(_origin_attribute(col, "xyz"), (0, 0, 0), f"{where}: origin xyz")
            spheres.setdefault(link_name, []).append((center, float(attribute(sphere, "radius", where))))
    return joints, spheres


def build_chain_quietly(text: str) -> pk.Chain:
    """pk.build_chain_from_urdf, without its stderr notes on tags it does not model (material, contact)."""
    try:
        from pytorch_kinematics.urdf_parser_py.xml_reflection import core
    except ImportError:  # another pytorch-kinematics layout: let it print
        return pk.build_chain_from_urdf(text)
    notes: list[str] = []
    previous, core.on_error = core.on_error, notes.append
    try:
        chain = pk.build_chain_from_urdf(text)
    finally:
        core.on_error = previous
    for note in notes:
        if not note.startswith("Unknown tag"):
            warnings.warn(f"URDF parser: {note}", stacklevel=3)
    return chain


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
