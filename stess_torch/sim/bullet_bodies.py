"""The bodies of a PyBullet world besides the robot: the scene's static obstacles and its dynamic objects."""

from __future__ import annotations

import numpy as np
import pybullet as pb

from ..errors import InputError
from ..geometry import Box, Cylinder, Plane, Sphere, matrix_to_quaternion
from .scene import SceneObject

__all__ = ["PALETTE", "z_to", "add_obstacle", "add_object", "add_objects"]

PALETTE = [
    (0.85, 0.33, 0.10, 1.0),
    (0.00, 0.45, 0.74, 1.0),
    (0.47, 0.67, 0.19, 1.0),
    (0.49, 0.18, 0.56, 1.0),
    (0.93, 0.69, 0.13, 1.0),
]


def z_to(axis) -> list[float]:
    """Quaternion (x, y, z, w) turning the z axis onto unit ``axis`` (shapes are built along z)."""
    a = np.asarray(axis, dtype=float)
    c = float(a[2])
    if c < -1 + 1e-12:  # opposite: any half turn about a horizontal axis
        return [1.0, 0.0, 0.0, 0.0]
    v = np.cross([0.0, 0.0, 1.0], a)
    q = np.array([v[0], v[1], v[2], 1.0 + c])
    return (q / np.linalg.norm(q)).tolist()


def add_obstacle(cid: int, name: str, index: int, prim, colors: dict, extent: float, margin: float) -> int:
    """A static body of obstacle ``prim`` in client ``cid``; infinite primitives get finite stand-ins of
    half size ``extent``; ``margin`` is its Bullet collision margin. Returns the body id."""
    kw = {"physicsClientId": cid}
    rgba = colors.get(name, PALETTE[index % len(PALETTE)])
    orn = [0.0, 0.0, 0.0, 1.0]
    if isinstance(prim, Box):
        h = prim.half_extents.tolist()
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=h, **kw)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=h, rgbaColor=rgba, **kw)
        assert prim.rotation is not None   # Box.__post_init__ sets it
        pos, orn = prim.center.tolist(), matrix_to_quaternion(prim.rotation)
    elif isinstance(prim, Sphere):
        col = pb.createCollisionShape(pb.GEOM_SPHERE, radius=prim.radius, **kw)
        vis = pb.createVisualShape(pb.GEOM_SPHERE, radius=prim.radius, rgbaColor=rgba, **kw)
        pos = prim.center.tolist()
    elif isinstance(prim, Cylinder):
        length = 2 * extent
        col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=prim.radius, height=length, **kw)
        vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=prim.radius, length=length, rgbaColor=rgba, **kw)
        pos, orn = prim.point.tolist(), z_to(prim.axis.tolist())
    elif isinstance(prim, Plane):
        n = prim.normal.tolist()
        # The collision plane is a true half-space; it is drawn as a thin square just below its surface.
        col = pb.createCollisionShape(pb.GEOM_PLANE, planeNormal=[0, 0, 1], **kw)
        thick = 1e-3
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[extent, extent, thick],
                                   visualFramePosition=[0, 0, -thick], rgbaColor=rgba, **kw)
        pos, orn = (prim.offset * prim.normal).tolist(), z_to(n)
    else:  # Scene validates types; this guards against a new primitive without a body
        raise InputError(f"obstacle {name!r}: BulletSim cannot build a {type(prim).__name__}")
    body = pb.createMultiBody(baseMass=0, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                              basePosition=pos, baseOrientation=orn, **kw)
    # Bullet rounds convex shapes by a collision margin (boxes: edges off by up to ~0.7 mm);
    # with none, clearances are the primitives' exact signed distances.
    pb.changeDynamics(body, -1, collisionMargin=margin, **kw)
    return body


def add_object(cid: int, obj: SceneObject) -> int:
    """A compound rigid body of the object's parts (boxes, spheres) at its start pose."""
    kw = {"physicsClientId": cid}
    types, half, radii, pos, orn = [], [], [], [], []
    for prim in obj.parts.values():
        if isinstance(prim, Box):
            types.append(pb.GEOM_BOX)
            half.append(prim.half_extents.tolist())
            radii.append(0.0)
            pos.append(prim.center.tolist())
            assert prim.rotation is not None   # Box.__post_init__ sets it
            orn.append(matrix_to_quaternion(prim.rotation))
        else:
            types.append(pb.GEOM_SPHERE)
            half.append([0.0, 0.0, 0.0])
            radii.append(prim.radius)
            pos.append(prim.center.tolist())
            orn.append([0.0, 0.0, 0.0, 1.0])
    col = pb.createCollisionShapeArray(types, radii=radii, halfExtents=half, collisionFramePositions=pos,
                                       collisionFrameOrientations=orn, **kw)
    vis = pb.createVisualShapeArray(types, radii=radii, halfExtents=half, visualFramePositions=pos,
                                    visualFrameOrientations=orn, rgbaColors=[list(obj.rgba)] * len(types), **kw)
    body = pb.createMultiBody(baseMass=obj.mass, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                              basePosition=list(obj.position), baseOrientation=list(obj.orientation), **kw)
    pb.changeDynamics(body, -1, lateralFriction=obj.friction, **kw)
    return body


def add_objects(w: dict, objects: dict[str, SceneObject], urdf_path: str, finger_joints: list[int],
                finger_friction: float) -> None:
    """Build the scene's dynamic objects in world ``w`` (into ``w["objects"]``) and roughen the fingers
    (``finger_joints``) for them."""
    cid = w["cid"]
    links = {pb.getJointInfo(w["robot"], j, physicsClientId=cid)[12].decode(): j
             for j in range(pb.getNumJoints(w["robot"], physicsClientId=cid))}
    w["objects"] = {}
    for name, obj in objects.items():
        unknown = sorted(set(obj.no_contact_links) - set(links))
        if unknown:
            raise InputError(f"object {name!r}: no_contact_links {unknown} are not links of {urdf_path}")
        body = add_object(cid, obj)
        for link in obj.no_contact_links:
            pb.setCollisionFilterPair(w["robot"], body, links[link], -1, 0, physicsClientId=cid)
        w["objects"][name] = body
    if objects:
        for j in finger_joints:
            pb.changeDynamics(w["robot"], j, lateralFriction=finger_friction, physicsClientId=cid)
