"""COLLADA (.dae) collision meshes without an optional dependency: the triangles, placed as PyBullet places them.

trimesh reads COLLADA only with pycollada installed. A collision mesh needs little of the format:
the ``<mesh>`` of each ``<geometry>`` (its POSITION source and its ``<triangles>``, ``<polylist>``
or ``<polygons>``, polygons as fans), the transforms of the ``<visual_scene>`` nodes that instance
them (``<matrix>``, ``<translate>``, ``<rotate>``, ``<scale>`` in document order) and the file's unit
(``<unit meter=...>``): the mesh where PyBullet's URDF importer collides it (which leaves ``<up_axis>``
unapplied). Without a visual scene every geometry is taken as it is.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ...errors import InputError

__all__ = ["read_collada"]


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _children(el: ET.Element, name: str) -> list[ET.Element]:
    return [c for c in el if _local(c.tag) == name]


def _first(el: ET.Element, name: str) -> ET.Element | None:
    found = _children(el, name)
    return found[0] if found else None


def _text(el: ET.Element, name: str) -> str:
    found = _first(el, name)
    return (found.text or "") if found is not None else ""


def _numbers(text: str | None) -> np.ndarray:
    return np.array([float(v) for v in (text or "").split()], dtype=np.float64)


def _node_transform(node: ET.Element) -> np.ndarray:
    T = np.eye(4)
    for el in node:
        kind = _local(el.tag)
        if kind not in ("matrix", "translate", "rotate", "scale"):
            continue
        v = _numbers(el.text)
        M = np.eye(4)
        if kind == "matrix":
            M = v.reshape(4, 4)
        elif kind == "translate":
            M[:3, 3] = v[:3]
        elif kind == "scale":
            M[:3, :3] = np.diag(v[:3])
        else:   # rotate: axis x y z, angle in degrees
            axis = v[:3] / np.linalg.norm(v[:3])
            a = math.radians(v[3])
            K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
            M[:3, :3] = np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K
        T = T @ M
    return T


def _triangles(mesh: ET.Element, where: str) -> np.ndarray:
    """(F,3,3) triangles of one ``<mesh>`` in its geometry's frame."""
    sources = {s.get("id"): s for s in _children(mesh, "source")}
    vertices = {v.get("id"): v for v in _children(mesh, "vertices")}

    def positions(url: str) -> np.ndarray:
        ref = url.lstrip("#")
        if ref in vertices:
            inp = next((i for i in _children(vertices[ref], "input") if i.get("semantic") == "POSITION"), None)
            if inp is None:
                raise InputError(f"{where}: <vertices id={ref!r}> has no POSITION input")
            ref = (inp.get("source") or "").lstrip("#")
        src = sources.get(ref)
        arr = _first(src, "float_array") if src is not None else None
        if src is None or arr is None:
            raise InputError(f"{where}: no <source id={ref!r}> with a float_array")
        tech = _first(src, "technique_common")
        acc = _first(tech, "accessor") if tech is not None else None
        stride = int(acc.get("stride", 3)) if acc is not None else 3
        return _numbers(arr.text).reshape(-1, stride)[:, :3]

    out = []
    for prim in mesh:
        kind = _local(prim.tag)
        if kind not in ("triangles", "polylist", "polygons"):
            continue
        inputs = _children(prim, "input")
        vin = next((i for i in inputs if i.get("semantic") == "VERTEX"), None)
        if vin is None:
            raise InputError(f"{where}: <{kind}> without a VERTEX input")
        stride = max(int(i.get("offset", 0)) for i in inputs) + 1
        offset = int(vin.get("offset", 0))
        pts = positions(vin.get("source") or "")
        if kind == "polygons":
            polys = [_numbers(p.text).astype(int)[offset::stride] for p in _children(prim, "p")]
        else:
            idx = _numbers(_text(prim, "p")).astype(int)[offset::stride]
            counts = [3] * (len(idx) // 3) if kind == "triangles" else _numbers(_text(prim, "vcount")).astype(int)
            starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int)
            polys = [idx[s:s + c] for s, c in zip(starts, counts, strict=True)]
        for poly in polys:
            for k in range(1, len(poly) - 1):   # a fan: what the importers do with a convex polygon
                out.append(pts[[poly[0], poly[k], poly[k + 1]]])
    return np.array(out, dtype=np.float64).reshape(-1, 3, 3)


def read_collada(path: str | Path) -> list[np.ndarray]:
    """The triangles of a COLLADA file, (F,3,3) in metres per instanced geometry; InputError naming the
    file when it cannot be read."""
    path = Path(path)
    where = str(path)
    try:
        root = ET.fromstring(path.read_bytes())
    except (OSError, ET.ParseError) as e:
        raise InputError(f"cannot read COLLADA mesh {path}: {e}") from None
    try:
        asset = _first(root, "asset")
        unit = _first(asset, "unit") if asset is not None else None
        scale = float(unit.get("meter", 1.0)) if unit is not None else 1.0
        top = np.eye(4)
        top[:3, :3] *= scale   # <up_axis> is not applied: PyBullet's URDF importer collides the mesh unturned
        geometries = {}
        for lib in _children(root, "library_geometries"):
            for g in _children(lib, "geometry"):
                mesh = _first(g, "mesh")
                if mesh is not None:
                    geometries[g.get("id")] = _triangles(mesh, f"{where}: <geometry id={g.get('id')!r}>")
        placed: list[tuple[np.ndarray, np.ndarray]] = []

        def walk(node: ET.Element, T: np.ndarray) -> None:
            T = T @ _node_transform(node)
            for inst in _children(node, "instance_geometry"):
                tri = geometries.get((inst.get("url") or "").lstrip("#"))
                if tri is not None:
                    placed.append((tri, T))
            for child in _children(node, "node"):
                walk(child, T)

        scenes = [s for lib in _children(root, "library_visual_scenes") for s in _children(lib, "visual_scene")]
        for scene in scenes[:1]:
            for node in _children(scene, "node"):
                walk(node, top)
        if not scenes:
            placed = [(tri, top) for tri in geometries.values()]
    except (ValueError, IndexError) as e:
        raise InputError(f"cannot read COLLADA mesh {path}: {type(e).__name__}: {e}") from None
    out = []
    for tri, T in placed:
        flat = tri.reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
        out.append(flat.reshape(-1, 3, 3))
    return [t for t in out if len(t)]
