"""A URDF link's collision geometry as convex elements whose points the spheres must hold (link frame).

A mesh triangle is its own hull (split at edge midpoints until no edge is longer than ``max_edge``);
a box is 12 triangles; a cylinder's side and caps are written as the 6- and 5-point elements the
package docstring (``robot.spheres``) describes. Meshes bring their PyBullet hulls along.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ...errors import InputError
from ..urdf import Vector3, attribute, resolve_uri

if TYPE_CHECKING:
    import trimesh

__all__ = ["ELEMENT_POINTS", "LinkGeometry", "Spheres", "link_geometry", "resolve_mesh_path", "mesh_not_found",
           "urdf_origin"]

ELEMENT_POINTS = 6   # points per element (shorter elements repeat their last point)

Spheres = list[tuple[Vector3, float]]   # [(centre, radius), ...] in the link's frame


@dataclass
class LinkGeometry:
    """A link's collision geometry in its own frame: the elements to enclose, the URDF's own spheres,
    the meshes (as trimesh objects, for sampling and volume) and the files they came from."""

    elements: np.ndarray            # (E,_K,3)
    spheres: Spheres                # <sphere> collisions, kept as they are
    meshes: list[trimesh.Trimesh]   # one per collision (mesh, box, cylinder), link frame
    hulls: list[trimesh.Trimesh]    # convex hulls PyBullet collides (one per mesh object), link frame
    files: list[Path]


def _floats(text: str | None, default: Sequence[float]) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split()) if text else tuple(default)


def urdf_origin(col: ET.Element) -> np.ndarray:
    """(4,4) the ``<origin>`` (xyz, rpy) of a URDF element, as the fit and the simulator read it."""
    origin = col.find("origin")
    xyz = _floats(origin.get("xyz") if origin is not None else None, (0, 0, 0))
    r, p, y = _floats(origin.get("rpy") if origin is not None else None, (0, 0, 0))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    T = np.eye(4)
    T[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],   # URDF: Rz(y) Ry(p) Rx(r)
                 [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                 [-sp, cp * sr, cp * cr]]
    T[:3, 3] = xyz
    return T


def resolve_mesh_path(filename: str, urdf_path: Path, package_dirs: Sequence[Path] = ()) -> Path | None:
    """A URDF mesh filename (``package://pkg/...``, ``file://...``, relative or absolute) as a file, or None
    (``robot.urdf.resolve_uri``)."""
    return resolve_uri(filename, urdf_path, package_dirs)


def mesh_not_found(where: str, filename: str, urdf_path: Path) -> InputError:
    """The error for a mesh URI that resolves to no file: where it was looked for, and the keys that add places."""
    how = (" (beside the URDF and in its ancestors, robot.package_dirs / package_dirs=, ROS_PACKAGE_PATH)"
           if filename.startswith("package://") else f" (looked beside {urdf_path})")
    return InputError(f"{where}: collision mesh {filename!r} not found{how}")


def _triangles_to_elements(tri: np.ndarray, max_edge: float) -> np.ndarray:
    """(T,3,3) triangles, split at edge midpoints until every edge is <= max_edge, as (E,ELEMENT_POINTS,3) elements."""
    done, todo = [], tri
    while len(todo):
        edges = np.linalg.norm(todo - np.roll(todo, 1, axis=1), axis=2).max(axis=1)
        done.append(todo[edges <= max_edge])
        big = todo[edges > max_edge]
        a, b, c = big[:, 0], big[:, 1], big[:, 2]
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        todo = np.concatenate([np.stack(t, axis=1) for t in ((a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca))]) \
            if len(big) else big
    tri = np.concatenate(done) if done else np.zeros((0, 3, 3))
    return np.concatenate([tri, np.repeat(tri[:, 2:], ELEMENT_POINTS - 3, axis=1)], axis=1)


def _cylinder_elements(radius: float, length: float, max_edge: float) -> np.ndarray:
    """Elements that contain the cylinder's surface (axis z, centred at the origin), per the module docstring."""
    n = max(16, math.ceil(2 * math.pi * radius / max_edge))
    th = np.linspace(0.0, 2 * math.pi, n + 1)
    u = np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=1)      # (n+1,3) unit directions
    mid = (th[:-1] + th[1:]) / 2
    t = np.stack([np.cos(mid), np.sin(mid), np.zeros_like(mid)], axis=1) / math.cos(math.pi / n)  # tangent meets
    zs = np.linspace(-length / 2, length / 2, max(1, math.ceil(length / max_edge)) + 1)
    ez = np.array([0.0, 0.0, 1.0])
    out = []
    for z0, z1 in zip(zs[:-1], zs[1:], strict=True):
        ring = [radius * u[:-1], radius * u[1:], radius * t]
        out.append(np.stack([p + z0 * ez for p in ring] + [p + z1 * ez for p in ring], axis=1))
    rho = np.linspace(0.0, radius, max(1, math.ceil(radius / max_edge)) + 1)
    for z in (-length / 2, length / 2):
        for ra, rb in zip(rho[:-1], rho[1:], strict=True):
            pts = [ra * u[:-1], ra * u[1:], rb * u[:-1], rb * u[1:], rb * t]
            e = np.stack([p + z * ez for p in pts], axis=1)
            out.append(np.concatenate([e, e[:, -1:]], axis=1))
    return np.concatenate(out)


def _load_mesh(path: Path, where: str) -> tuple[trimesh.Trimesh, list[trimesh.Trimesh]]:
    """(merged trimesh, [hull per object]) of a mesh file; InputError naming it if it cannot be read."""
    import trimesh  # imported lazily: only mesh robots need it

    if path.suffix.lower() == ".dae":   # our reader: trimesh's needs pycollada, and places nodes its own way
        from .collada import read_collada

        pieces = [trimesh.Trimesh(vertices=t.reshape(-1, 3), faces=np.arange(3 * len(t)).reshape(-1, 3))
                  for t in read_collada(path)]
    else:
        try:
            scene = trimesh.load(str(path), force="scene", split_object=True, group_material=False, process=False)
            # force="scene" always gives a Scene, which trimesh's annotation (any Geometry) does not say
            if not isinstance(scene, trimesh.Scene):
                raise TypeError(f"trimesh.load gave a {type(scene).__name__}, not a Scene")
            # the pieces with triangles: only meshes have faces (paths and point clouds have none)
            pieces = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces) > 0]
        except Exception as e:  # trimesh raises many types (ValueError, KeyError, ImportError for .dae, ...)
            raise InputError(f"{where}: cannot read collision mesh {path}: {type(e).__name__}: {e}") from e
    if not pieces:
        raise InputError(f"{where}: cannot read collision mesh {path}: it holds no triangles")
    merged = trimesh.util.concatenate(pieces)
    if not isinstance(merged, trimesh.Trimesh):   # meshes concatenate to a mesh; the annotation says Geometry
        raise InputError(f"{where}: the pieces of collision mesh {path} do not merge into one mesh")
    try:
        hulls = [p.convex_hull for p in pieces]
    except Exception as e:  # a flat or degenerate piece: qhull fails
        raise InputError(f"{where}: cannot take the convex hull of {path}: {type(e).__name__}: {e}") from e
    return merged, hulls


def link_geometry(urdf_path: Path, link: ET.Element, max_edge: float,
                  package_dirs: Sequence[Path] = ()) -> LinkGeometry:
    """The collision geometry of one ``<link>`` element as elements (link frame), spheres and meshes
    (STL, OBJ, DAE: whatever trimesh reads)."""
    import trimesh

    urdf_path = Path(urdf_path)
    name = link.get("name")
    where = f"{urdf_path.name}: link {name!r}"
    elements, spheres, meshes, hulls, files = [], [], [], [], []
    for col in link.findall("collision"):
        T = urdf_origin(col)
        geo = col.find("geometry")
        kind = next(iter(geo), None) if geo is not None else None
        if kind is None:
            raise InputError(f"{where}: a <collision> without <geometry>")
        if kind.tag == "sphere":
            x, y, z = T[:3, 3]
            spheres.append(((float(x), float(y), float(z)), float(attribute(kind, "radius", where))))
            continue
        if kind.tag == "mesh":
            filename = kind.get("filename", "")
            path = resolve_mesh_path(filename, urdf_path, package_dirs)
            if path is None:
                raise mesh_not_found(where, filename, urdf_path)
            mesh, piece_hulls = _load_mesh(path, where)
            S = np.diag([*_floats(kind.get("scale"), (1, 1, 1)), 1.0])
            mesh, piece_hulls = mesh.copy(), [h.copy() for h in piece_hulls]
            for m in [mesh, *piece_hulls]:
                m.apply_transform(T @ S)
            files.append(path)
            meshes.append(mesh)
            hulls.extend(piece_hulls)
            tri = np.concatenate([mesh.triangles] + [h.triangles for h in piece_hulls])
            elements.append(_triangles_to_elements(tri, max_edge))
        elif kind.tag == "box":
            box = trimesh.creation.box(extents=_floats(kind.get("size"), (0, 0, 0)), transform=T)
            meshes.append(box)
            elements.append(_triangles_to_elements(box.triangles, max_edge))
        elif kind.tag == "cylinder":
            r, length = float(attribute(kind, "radius", where)), float(attribute(kind, "length", where))
            meshes.append(trimesh.creation.cylinder(radius=r, height=length, sections=64, transform=T))
            e = _cylinder_elements(r, length, max_edge)
            elements.append(e @ T[:3, :3].T + T[:3, 3])
        else:
            raise InputError(f"{where}: unsupported collision geometry <{kind.tag}>")
    E = np.concatenate(elements) if elements else np.zeros((0, ELEMENT_POINTS, 3))
    return LinkGeometry(E, spheres, meshes, hulls, files)
