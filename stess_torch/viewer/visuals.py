"""A robot's URDF visuals (primitives and meshes) as the viewer draws them, meshes read once per process."""

from __future__ import annotations

import functools
import logging
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ..robot.urdf import UrdfFile, UrdfJoint, joint_transform

if TYPE_CHECKING:   # annotations only
    import trimesh

RGB = tuple[int, int, int]


def rgb255(c: Sequence[float]) -> RGB:
    """0-255 colour of an (r, g, b) in [0, 1]."""
    r, g, b = (int(255 * v) for v in c)
    return r, g, b


@dataclass
class _Visual:
    origin: np.ndarray          # (4,4) link frame -> visual frame
    kind: str                   # box, cylinder, sphere, mesh
    params: dict[str, Any]
    rgb: RGB


def _vec3(text: str) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in text.split())
    return x, y, z


def _origin(el: ET.Element | None) -> np.ndarray:
    o = el.find("origin") if el is not None else None
    xyz = _vec3(o.get("xyz", "0 0 0")) if o is not None else (0.0, 0.0, 0.0)
    rpy = _vec3(o.get("rpy", "0 0 0")) if o is not None else (0.0, 0.0, 0.0)
    # A fixed joint's transform is the URDF origin convention: reuse the robot's own implementation.
    return joint_transform(UrdfJoint("", "fixed", "", "", xyz, rpy, (1, 0, 0), 0, 0, 0), 0.0).numpy()


def urdf_visuals(urdf: UrdfFile) -> dict[str, list[_Visual]]:
    """link name -> its <visual> elements (primitives, or meshes as the URDF's URIs resolve)."""
    root = urdf.root
    colours: dict[str, tuple[float, ...]] = {}
    for m in root.findall("material"):
        c = m.find("color")
        if c is not None:
            colours[m.get("name", "")] = tuple(float(v) for v in c.attrib["rgba"].split()[:3])
    out: dict[str, list[_Visual]] = {}
    for link in root.findall("link"):
        for vis in link.findall("visual"):
            geo = vis.find("geometry")
            if geo is None or len(geo) == 0:
                continue
            g = geo[0]
            mat = vis.find("material")
            rgb: tuple[float, ...] = (0.8, 0.8, 0.8)
            if mat is not None:
                c = mat.find("color")
                rgb = tuple(float(v) for v in c.attrib["rgba"].split()[:3]) if c is not None else \
                    colours.get(mat.get("name", ""), rgb)
            params: dict[str, Any]
            if g.tag == "box":
                params = {"size": tuple(float(v) for v in g.attrib["size"].split())}
            elif g.tag == "cylinder":
                params = {"radius": float(g.attrib["radius"]), "length": float(g.attrib["length"])}
            elif g.tag == "sphere":
                params = {"radius": float(g.attrib["radius"])}
            elif g.tag == "mesh":
                name = g.get("filename", "")
                file = urdf.resolve(name)
                if file is None:
                    logging.getLogger(__name__).warning("%s: visual mesh %r not found", urdf.path.name, name)
                    continue
                scale = tuple(float(v) for v in g.get("scale", "1 1 1").split())
                params = {"file": file, "scale": scale}
            else:
                continue
            out.setdefault(link.get("name", ""), []).append(
                _Visual(_origin(vis), g.tag, params, rgb255(rgb)))
    return out


@functools.lru_cache(maxsize=64)
def load_mesh(file: Path, scale: tuple[float, ...]) -> trimesh.Trimesh | None:
    """A trimesh of one URDF mesh file, textures flattened to vertex colours (None if unreadable)."""
    import trimesh

    try:
        mesh = cast(trimesh.Trimesh, trimesh.load(str(file), force="mesh"))   # force="mesh": one Trimesh
    except Exception:   # a missing or broken mesh file: draw the rest of the robot
        return None
    if scale != (1.0, 1.0, 1.0):
        mesh.apply_scale(scale)
    if isinstance(mesh.visual, trimesh.visual.TextureVisuals):
        mesh.visual = mesh.visual.to_color()
    return mesh


