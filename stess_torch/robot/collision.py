"""Collision spheres: the sphere type, and the spheres of a URDF's links put on the chain.

pytorch-kinematics keeps no collision geometry: the spheres come from the URDF's own ``<sphere>``
collisions and from the fit (``spheres``) of every other collision geometry, and a sphere on a
link off the chain (a finger) is carried onto its nearest chain ancestor, with the off-chain
joints held at given values.
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import pytorch_kinematics as pk
import torch

from ..errors import InputError
from .spheres import FitOptions, Spheres, fit_link, has_fittable_geometry
from .urdf import UrdfFile, UrdfJoint, attribute, joint_transform, vector3

__all__ = ["SphereSpec", "CollisionSphere", "host_is_moved", "moved_link_spheres", "static_link_spheres",
           "chain_spheres"]


@dataclass(frozen=True)
class CollisionSphere:
    """A sphere rigidly attached to a chain link: ``center`` (3,) in that link's frame, radius in m."""

    link: str
    center: torch.Tensor
    radius: float


# Spheres as given: {link: [(center (3,), radius), ...]} or a list of CollisionSphere.
SphereSpec = Mapping[str, Sequence[tuple[Sequence[float] | torch.Tensor, float]]] | Sequence[CollisionSphere]


def host_is_moved(link: str, chain: pk.SerialChain, joints: Mapping[str, UrdfJoint]) -> bool:
    """Whether a chain joint moves ``link`` (a chain link or one hanging off the chain)."""
    dofs = set(chain.get_joint_parameter_names())
    root = min(chain.frame_to_idx, key=chain.frame_to_idx.get)
    while link != root and link in joints:
        if joints[link].name in dofs:
            return True
        link = joints[link].parent
    return False


def moved_link_spheres(urdf: UrdfFile, chain: pk.SerialChain, joints: Mapping[str, UrdfJoint],
                       opts: FitOptions) -> dict[str, Spheres]:
    """Fitted spheres of every link a chain joint moves, in the link's own frame (moved later)."""
    out = {}
    for link in urdf.links():
        name = attribute(link, "name", urdf.path.name)
        if has_fittable_geometry(link) and host_is_moved(name, chain, joints):
            out[name] = fit_link(urdf.path, link, opts, package_dirs=urdf.package_dirs)
    return out


def static_link_spheres(urdf: UrdfFile, chain: pk.SerialChain, joints: Mapping[str, UrdfJoint],
                        opts: FitOptions) -> dict[str, Spheres]:
    """Spheres on the links no chain joint moves: fitted to their collision geometry, or to their visual
    geometry where they have none (YuMi's body is drawn, not collided: it still blocks the arm)."""
    out = {}
    for link in urdf.links():
        name = attribute(link, "name", urdf.path.name)
        if host_is_moved(name, chain, joints):
            continue
        if not link.findall("collision"):
            shadow = ET.Element("link", name=name)
            for vis in link.findall("visual"):
                col = copy.deepcopy(vis)
                col.tag = "collision"
                shadow.append(col)
            link = shadow
        given: Spheres = []
        for c in link.findall("collision"):
            sphere = c.find("geometry/sphere")
            if sphere is None:
                continue
            origin = c.find("origin")
            where = f"{urdf.path.name}: link {name!r}: sphere collision"
            center = vector3(origin.get("xyz", "0 0 0") if origin is not None else "0 0 0", (0, 0, 0), where)
            given.append((center, float(attribute(sphere, "radius", where))))
        fitted = fit_link(urdf.path, link, opts, package_dirs=urdf.package_dirs) if has_fittable_geometry(link) else []
        if given or fitted:
            out[name] = given + fitted
    return out


def chain_spheres(spec: SphereSpec, chain_links: set[str], joints: Mapping[str, UrdfJoint],
                   off_chain_q: Mapping[str, float], urdf_name: str) -> list[CollisionSphere]:
    """Sphere list on chain links; spheres on off-chain links are moved onto their chain ancestor."""
    if isinstance(spec, Mapping):
        items = [(link, c, r) for link, lst in spec.items() for c, r in lst]
    else:
        items = [(s.link, s.center, s.radius) for s in spec]
    known_joints = {j.name for j in joints.values()}
    unknown = sorted(set(off_chain_q) - known_joints)
    if unknown:
        raise InputError(f"off_chain_joint_positions: unknown joints {unknown} in {urdf_name}")
    out = []
    for link, center, radius in items:
        c = torch.as_tensor(center, dtype=torch.float64).reshape(-1)
        if c.shape != (3,) or not float(radius) > 0:
            raise InputError(f"collision sphere on {link!r}: need a (3,) center and a positive radius, "
                             f"got center shape {tuple(c.shape)}, radius {radius}")
        T = torch.eye(4, dtype=torch.float64)
        host = link
        while host not in chain_links:
            j = joints.get(host)
            if j is None:  # reached the URDF root without meeting the chain: not on this arm
                break
            T = joint_transform(j, float(off_chain_q.get(j.name, 0.0))) @ T
            host = j.parent
        if host not in chain_links:
            continue
        c = T[:3, :3] @ c + T[:3, 3]
        out.append(CollisionSphere(host, c, float(radius)))
    return out
