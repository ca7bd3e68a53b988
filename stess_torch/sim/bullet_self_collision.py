"""PyBullet's self-collision, made to agree with the self-collision level of the hierarchy.

Adjacent links (a link and its nearest ancestor with geometry) and the off-chain
links held as one part never collide; the robot's static links that the URDF only
draws (the YuMi's body) become static bodies from their visuals; pairs built to
touch at home are left out of the count.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import pybullet as pb
import torch

from ..errors import InputError
from ..geometry import matrix_to_quaternion
from ..robot.spheres import resolve_mesh_path, urdf_origin
from ..robot.urdf import read_urdf

if TYPE_CHECKING:   # annotations only
    from ..robot import Robot

__all__ = ["exclude_adjacent", "add_drawn_parts", "visual_shape", "touching", "exclude", "MeshSelfContacts"]


def exclude_adjacent(rid: int, cid: int, chain_links: set[str]) -> None:
    """No self-collision between a link and its nearest ancestor that has collision geometry: PyBullet
    excludes only the parent, and a link with no geometry between (panda_link8 between panda_link7
    and panda_hand) would leave two links that touch by construction pressing on each other.
    Nor between links off the chain that hang from the same chain link (the two fingers): the
    controller holds them as one rigid part (open), so it can neither see nor avoid their contact."""
    def has_shape(i):
        return bool(pb.getCollisionShapeData(rid, i, physicsClientId=cid))

    def info(i):
        return pb.getJointInfo(rid, i, physicsClientId=cid)

    hosts: dict[int, list[int]] = {}
    for i in range(pb.getNumJoints(rid, physicsClientId=cid)):
        parent = info(i)[16]
        while parent >= 0 and not has_shape(parent):
            parent = info(parent)[16]
        pb.setCollisionFilterPair(rid, rid, i, parent, 0, physicsClientId=cid)
        if info(i)[12].decode() not in chain_links:
            host = info(i)[16]
            while host >= 0 and info(host)[12].decode() not in chain_links:
                host = info(host)[16]
            hosts.setdefault(host, []).append(i)
    for group in hosts.values():
        for a in group:
            for b in group:
                if a < b:
                    pb.setCollisionFilterPair(rid, rid, a, b, 0, physicsClientId=cid)


def add_drawn_parts(rid: int, cid: int, robot, urdf_path: str, margin: float) -> list[int]:
    """Static bodies for the robot's static links that the URDF draws but does not collide (YuMi's body
    and base), built from their ``<visual>`` geometry; returns their body ids.

    These are the links whose visuals ``Robot`` fits its ``static_spheres`` to, the obstacles of the
    self-collision level: without them PyBullet could not see the arm strike its own torso. They are
    separate bodies, so the arm–obstacle clearances stay the arm's own. A robot link whose nearest
    ancestor with geometry is such a link (the YuMi's first link on the body) never counts against it,
    as ``SelfClearance`` pairs no adjacent links."""
    kw = {"physicsClientId": cid}
    static = {s.link for s in getattr(robot, "static_spheres", [])}
    if not static:
        return []
    urdf = read_urdf(urdf_path, getattr(robot, "package_dirs", ()))
    links = {lk.get("name"): lk for lk in urdf.links()}
    drawn = {n for n in static if n in links and not links[n].findall("collision") and links[n].findall("visual")}
    if not drawn:
        return []
    index = {pb.getBodyInfo(rid, **kw)[0].decode(): -1}
    parent = {}
    for j in range(pb.getNumJoints(rid, **kw)):
        info = pb.getJointInfo(rid, j, **kw)
        index[info[12].decode()] = j
        parent[j] = info[16]
    bodies: list[int] = []
    by_link: dict[int, list[int]] = {}   # link index -> the static bodies drawn for it
    for name in sorted(drawn):
        j = index[name]
        if j < 0:   # the base's reported pose is its inertial frame: undo the inertial offset
            com_p, com_q = pb.getBasePositionAndOrientation(rid, **kw)
            ip, iq = pb.getDynamicsInfo(rid, -1, **kw)[3:5]
            lp, lq = pb.multiplyTransforms(com_p, com_q, *pb.invertTransform(ip, iq))
        else:
            lp, lq = pb.getLinkState(rid, j, computeForwardKinematics=True, **kw)[4:6]
        for vis in links[name].findall("visual"):
            col = visual_shape(vis, name, cid, urdf_path, urdf.package_dirs)
            T = urdf_origin(vis)   # the URDF origin convention the sphere fit uses
            vp, vq = pb.multiplyTransforms(lp, lq, T[:3, 3].tolist(),
                                           matrix_to_quaternion(torch.as_tensor(T[:3, :3])))
            body = pb.createMultiBody(baseMass=0, baseCollisionShapeIndex=col, baseVisualShapeIndex=-1,
                                      basePosition=vp, baseOrientation=vq, **kw)
            pb.changeDynamics(body, -1, collisionMargin=margin, **kw)
            bodies.append(body)
            by_link.setdefault(j, []).append(body)
    # adjacency as the self-collision level reads it: a link's nearest ancestor with geometry
    for i in range(pb.getNumJoints(rid, **kw)):
        a = parent[i]
        while a >= 0 and a not in by_link and not pb.getCollisionShapeData(rid, a, **kw):
            a = parent[a]
        for body in by_link.get(a, []):
            pb.setCollisionFilterPair(rid, body, i, -1, 0, **kw)
    return bodies


def visual_shape(vis: ET.Element, link: str, cid: int, urdf_path: str, package_dirs: Sequence[Path] = ()) -> int:
    """A collision shape of one ``<visual>`` element's geometry (box, sphere, cylinder or mesh)."""
    kw = {"physicsClientId": cid}
    geo = vis.find("geometry")
    kind = geo[0] if geo is not None and len(geo) else None
    if kind is None:
        raise InputError(f"{Path(urdf_path).name}: link {link!r}: a <visual> without geometry")

    def needed(key: str) -> str:   # a required attribute of the geometry element
        value = kind.get(key)
        if value is None:
            raise InputError(f"{Path(urdf_path).name}: link {link!r}: a <{kind.tag}> visual without {key!r}")
        return value

    if kind.tag == "box":
        half = [float(v) / 2 for v in needed("size").split()]
        return pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, **kw)
    if kind.tag == "sphere":
        return pb.createCollisionShape(pb.GEOM_SPHERE, radius=float(needed("radius")), **kw)
    if kind.tag == "cylinder":
        return pb.createCollisionShape(pb.GEOM_CYLINDER, radius=float(needed("radius")),
                                       height=float(needed("length")), **kw)
    if kind.tag == "mesh":
        f = resolve_mesh_path(kind.get("filename", ""), Path(urdf_path), package_dirs)
        if f is None:
            raise InputError(f"{Path(urdf_path).name}: link {link!r}: visual mesh "
                             f"{kind.get('filename')!r} not found")
        scale = [float(v) for v in (kind.get("scale") or "1 1 1").split()]
        return pb.createCollisionShape(pb.GEOM_MESH, fileName=str(f), meshScale=scale, **kw)
    raise InputError(f"{Path(urdf_path).name}: link {link!r}: cannot collide a <{kind.tag}> visual")


def touching(w: dict) -> list[tuple[int, int, int]]:
    """(link a, body b, link b) pairs PyBullet finds in contact at home (the robot is there now): built
    to touch (the YuMi's wrist link 5 and gripper, across the short link 7 that has no geometry).
    Counting them would report a contact in every roll-out that no controller could avoid;
    ``SelfClearance`` keeps such a pair from going deeper than at home, which PyBullet's contact
    points cannot tell from touching, so the pair is left out of the count."""
    cid, rid = w["cid"], w["robot"]
    pb.performCollisionDetection(physicsClientId=cid)
    out = {(p[3], rid, p[4]) for p in pb.getContactPoints(rid, rid, physicsClientId=cid)}
    for b in w["static_parts"]:
        out |= {(p[3], b, -1) for p in pb.getContactPoints(rid, b, physicsClientId=cid)}
    # as indices into this world's bodies, so every later world excludes the same pairs
    parts = {b: i for i, b in enumerate(w["static_parts"])}
    return sorted((a, -1 if b == rid else parts[b], lb) for a, b, lb in out)


def exclude(w: dict, pairs: list[tuple[int, int, int]]) -> None:
    """Switch off, in world ``w``, the self-collision ``pairs`` that touch at home (``touching``)."""
    for a, part, lb in pairs:
        other = w["robot"] if part < 0 else w["static_parts"][part]
        pb.setCollisionFilterPair(w["robot"], other, a, lb, 0, physicsClientId=w["cid"])


class MeshSelfContacts:
    """The arm in a PyBullet DIRECT client with its self-collision as ``BulletSim(self_collision=True)``
    has it (``bullet_self_collision.exclude_adjacent``): which link pairs touch at a configuration.

    Links next to each other (a link and its nearest ancestor with geometry) and off-chain links that
    hang from the same chain link (the fingers) are left out: they meet by design.
    """

    def __init__(self, robot: Robot) -> None:
        self.pb, self.robot = pb, robot
        self.cid = pb.connect(pb.DIRECT)
        kw = {"physicsClientId": self.cid}
        self.rid = pb.loadURDF(str(robot.urdf_path), useFixedBase=True,
                               flags=pb.URDF_USE_SELF_COLLISION | pb.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT, **kw)
        exclude_adjacent(self.rid, self.cid, set(robot.link_names))
        joints = {pb.getJointInfo(self.rid, j, **kw)[1].decode(): j for j in range(pb.getNumJoints(self.rid, **kw))}
        self.dofs = [joints[n] for n in robot.joint_names]
        for name, value in robot.off_chain_joint_positions.items():
            if name in joints:
                pb.resetJointState(self.rid, joints[name], value, **kw)

    def touching(self, q: torch.Tensor) -> list[tuple[int, int]]:
        """The (link index, link index) pairs in contact at configuration ``q`` (n,)."""
        kw = {"physicsClientId": self.cid}
        for j, v in zip(self.dofs, q.tolist(), strict=True):
            self.pb.resetJointState(self.rid, j, v, **kw)
        self.pb.performCollisionDetection(**kw)
        return sorted({(p[3], p[4]) for p in self.pb.getContactPoints(self.rid, self.rid, **kw)})

    def close(self) -> None:
        self.pb.disconnect(physicsClientId=self.cid)
