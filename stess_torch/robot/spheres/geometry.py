"""Collision spheres fitted to a URDF link's collision geometry (meshes, boxes, cylinders).

The guarantee is exact, not statistical: every point of the link's collision
surface lies inside the union of its fitted spheres. The argument:

1. The surface is written as a union of small convex *elements*, each given by a
   few points whose convex hull contains its piece of the surface:
   - a mesh triangle is its own convex hull (3 points); long triangles are split
     at their edge midpoints (the 4 halves tile the triangle exactly) until no
     edge is longer than ``max_edge``;
   - a box is 12 triangles, treated like a mesh;
   - a cylinder's side between angles θ_i, θ_i+1 and heights z_j, z_j+1: the arc
     lies in the triangle (p_i, p_i+1, t_i), t_i being where the tangents at p_i
     and p_i+1 meet, so the patch lies in the hull of those 3 points at both
     heights (6 points); a cap's ring sector between radii ρ_a < ρ_b lies beyond
     the inner chord and inside the outer tangent triangle (5 points).
2. A ball is convex: it contains an element's convex hull as soon as it contains
   the element's points. Each element is assigned to one sphere whose radius is
   the largest distance from its centre to the points of its elements, so the
   union of spheres contains every element, hence the surface. No sampling gap:
   the bound is exact up to float64 rounding (radii get +1e-9 m).

Meshes are collided by PyBullet as the convex hull of each object (``o`` group)
in the file (docs/protocol.md, "Collision geometry"): the hull's triangles are
added to the mesh's own, so the spheres enclose both the mesh surface and what
PyBullet collides. ``<sphere>`` collisions are kept as they are (they are
spheres already).

The fit (a k-center clustering of the elements with a minimax centre per
cluster, then moves of elements into smaller spheres that already hold them,
kept while the sum of r³ falls) only decides how tight the spheres are, never whether they enclose: the
radius is always measured. It is deterministic (farthest-point initialisation
from a fixed start, no randomness), and cached per link under
``$STESS_TORCH_CACHE`` (default ``~/.cache/stess_torch``), keyed by the sha256 of
the mesh files' contents, the link's collision XML and the fit parameters.
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["FitOptions", "LinkGeometry", "link_geometry", "fit_elements", "fit_link", "fit_link_spheres",
           "fit_urdf_spheres", "has_fittable_geometry", "resolve_mesh_path", "cache_dir", "fit_within",
           "sphere_excess"]

_VERSION = 1      # bump when the fit changes: old cache entries are then ignored
_K = 6            # points per element (shorter elements repeat their last point)

Spheres = list[tuple[tuple[float, float, float], float]]


@dataclass(frozen=True)
class FitOptions:
    """``spheres_per_link``: at most that many spheres per link (fewer where the link is small);
    ``max_edge`` (m): elements are split until no edge is longer (smaller: tighter, slower).

    ``max_excess`` (m), the tolerance: if set, it replaces ``spheres_per_link``. Each link gets as
    many spheres as it takes (at most ``max_spheres``) that no sphere reaches farther than
    ``max_excess`` (+1e-9) outside the convex hull of the link's collision geometry
    (:func:`sphere_excess`); a link that would need more is an InputError naming it. They still
    enclose the surface exactly. None (default): ``spheres_per_link`` spheres."""

    spheres_per_link: int = 3
    max_edge: float = 0.02
    max_excess: float | None = None
    max_spheres: int = 64

    def __post_init__(self):
        for key in ("spheres_per_link", "max_spheres"):   # counts: 2.5 must not become 2
            k = getattr(self, key)
            if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 1:
                raise InputError(f"{key} must be an integer >= 1, got {k!r}")
        if not self.max_edge > 0:
            raise InputError(f"max_edge must be > 0, got {self.max_edge}")
        x = self.max_excess
        if x is not None and (isinstance(x, bool) or not isinstance(x, (int, float)) or not x > 0):
            raise InputError(f"max_excess must be a positive number of metres or None, got {x!r}")


@dataclass
class LinkGeometry:
    """A link's collision geometry in its own frame: the elements to enclose, the URDF's own spheres,
    the meshes (as trimesh objects, for sampling and volume) and the files they came from."""

    elements: np.ndarray            # (E,_K,3)
    spheres: Spheres                # <sphere> collisions, kept as they are
    meshes: list                    # trimesh.Trimesh per collision (mesh, box, cylinder), link frame
    hulls: list                     # convex hulls PyBullet collides (one per mesh object), link frame
    files: list[Path]


def cache_dir() -> Path:
    return Path(os.environ.get("STESS_TORCH_CACHE") or Path.home() / ".cache" / "stess_torch")


# ---- URDF geometry -> elements ---------------------------------------------------------------

def _floats(text: str | None, default) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split()) if text else tuple(default)


def _origin(col: ET.Element) -> np.ndarray:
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


def resolve_mesh_path(filename: str, urdf_path: Path) -> Path | None:
    """A URDF mesh filename (``package://pkg/...``, ``file://...``, relative or absolute) as a file, or None."""
    if filename.startswith("file://"):
        p = Path(filename[len("file://"):])
        return p if p.is_file() else None
    base = urdf_path.parent
    if not filename.startswith("package://"):
        p = Path(filename) if Path(filename).is_absolute() else base / filename
        return p if p.is_file() else None
    rest = Path(filename[len("package://"):])
    # no ROS package path here: look beside the URDF and in its ancestors, with and without the package name
    tails = [rest] + ([Path(*rest.parts[1:])] if len(rest.parts) > 1 else [])
    for d in [base, *base.parents]:
        for tail in tails:
            if (d / tail).is_file():
                return d / tail
    return None


def _triangles_to_elements(tri: np.ndarray, max_edge: float) -> np.ndarray:
    """(T,3,3) triangles, split at edge midpoints until every edge is <= max_edge, as (E,_K,3) elements."""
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
    return np.concatenate([tri, np.repeat(tri[:, 2:], _K - 3, axis=1)], axis=1)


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
    for z0, z1 in zip(zs[:-1], zs[1:]):
        ring = [radius * u[:-1], radius * u[1:], radius * t]
        out.append(np.stack([p + z0 * ez for p in ring] + [p + z1 * ez for p in ring], axis=1))
    rho = np.linspace(0.0, radius, max(1, math.ceil(radius / max_edge)) + 1)
    for z in (-length / 2, length / 2):
        for ra, rb in zip(rho[:-1], rho[1:]):
            pts = [ra * u[:-1], ra * u[1:], rb * u[:-1], rb * u[1:], rb * t]
            e = np.stack([p + z * ez for p in pts], axis=1)
            out.append(np.concatenate([e, e[:, -1:]], axis=1))
    return np.concatenate(out)


def _load_mesh(path: Path, where: str):
    """(merged trimesh, [hull per object]) of a mesh file; InputError naming it if it cannot be read."""
    import trimesh  # imported lazily: only mesh robots need it

    try:
        scene = trimesh.load(str(path), force="scene", split_object=True, group_material=False, process=False)
        pieces = [g for g in scene.dump() if len(getattr(g, "faces", ())) > 0]
    except Exception as e:  # trimesh raises many types (ValueError, KeyError, ImportError for .dae, ...)
        raise InputError(f"{where}: cannot read collision mesh {path}: {type(e).__name__}: {e}") from e
    if not pieces:
        raise InputError(f"{where}: cannot read collision mesh {path}: it holds no triangles")
    merged = trimesh.util.concatenate(pieces)
    try:
        hulls = [p.convex_hull for p in pieces]
    except Exception as e:  # a flat or degenerate piece: qhull fails
        raise InputError(f"{where}: cannot take the convex hull of {path}: {type(e).__name__}: {e}") from e
    return merged, hulls


def link_geometry(urdf_path: Path, link: ET.Element, max_edge: float) -> LinkGeometry:
    """The collision geometry of one ``<link>`` element as elements (link frame), spheres and meshes."""
    import trimesh

    urdf_path = Path(urdf_path)
    name = link.get("name")
    where = f"{urdf_path.name}: link {name!r}"
    elements, spheres, meshes, hulls, files = [], [], [], [], []
    for col in link.findall("collision"):
        T = _origin(col)
        geo = col.find("geometry")
        kind = next(iter(geo), None) if geo is not None else None
        if kind is None:
            raise InputError(f"{where}: a <collision> without <geometry>")
        if kind.tag == "sphere":
            spheres.append((tuple(float(v) for v in T[:3, 3]), float(kind.get("radius"))))
            continue
        if kind.tag == "mesh":
            filename = kind.get("filename", "")
            path = resolve_mesh_path(filename, urdf_path)
            if path is None:
                raise InputError(f"{where}: collision mesh {filename!r} not found (looked beside {urdf_path})")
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
            r, length = float(kind.get("radius")), float(kind.get("length"))
            meshes.append(trimesh.creation.cylinder(radius=r, height=length, sections=64, transform=T))
            e = _cylinder_elements(r, length, max_edge)
            elements.append(e @ T[:3, :3].T + T[:3, 3])
        else:
            raise InputError(f"{where}: unsupported collision geometry <{kind.tag}>")
    E = np.concatenate(elements) if elements else np.zeros((0, _K, 3))
    return LinkGeometry(E, spheres, meshes, hulls, files)


# ---- the fit ---------------------------------------------------------------------------------

def _minimax_center(points: np.ndarray, iters: int = 200) -> np.ndarray:
    """Approximate minimum enclosing ball centre (Badoiu-Clarkson steps) of the points' hull vertices.

    Only the centre comes from here; the radius is measured afterwards, so an
    inexact centre costs tightness, never coverage.
    """
    from scipy.spatial import ConvexHull, QhullError

    pts = points
    try:
        pts = pts[ConvexHull(pts).vertices]      # the ball of a set is the ball of its hull's vertices
    except (QhullError, ValueError):          # flat or tiny sets: keep every point
        pass
    c = pts.mean(axis=0)
    for i in range(iters):
        far = pts[np.argmax(((pts - c) ** 2).sum(axis=1))]
        c = c + (far - c) / (i + 2)
    return c


def fit_elements(elements: np.ndarray, n_spheres: int) -> tuple[np.ndarray, np.ndarray]:
    """Spheres (centres (K,3), radii (K,)) whose union contains every element's points, K <= n_spheres."""
    E = len(elements)
    if E == 0:
        return np.zeros((0, 3)), np.zeros(0)
    cent = elements.mean(axis=1)                                       # (E,3)
    K = min(n_spheres, E)
    # farthest-point initialisation from the element farthest from the mean: deterministic
    idx = [int(np.argmax(np.linalg.norm(cent - cent.mean(axis=0), axis=1)))]
    dmin = np.linalg.norm(cent - cent[idx[0]], axis=1)
    for _ in range(K - 1):
        idx.append(int(np.argmax(dmin)))
        dmin = np.minimum(dmin, np.linalg.norm(cent - cent[idx[-1]], axis=1))
    centers = cent[idx]
    labels = None
    # elements share their points: work on the distinct points, elements index them
    verts, inv = np.unique(elements.reshape(-1, 3), axis=0, return_inverse=True)
    inv = inv.reshape(E, _K)
    for _ in range(12):
        # reach[e,k]: the radius sphere k needs to hold element e
        d = ((verts[:, None] - centers[None]) ** 2).sum(-1)                     # (V,K)
        reach = d[inv].max(axis=1)                                             # (E,K)
        new = reach.argmin(axis=1)
        if labels is not None and np.array_equal(new, labels):
            break
        used = np.unique(new)                        # drop clusters that lost every element
        labels = np.searchsorted(used, new)
        K = len(used)
        centers = np.stack([_minimax_center(verts[np.unique(inv[labels == k])]) for k in range(K)])
    centers, labels = _shrink(verts, inv, centers, labels)
    reach = np.linalg.norm(elements - centers[labels][:, None], axis=-1).max(axis=1)
    radii = np.array([reach[labels == k].max() for k in range(len(centers))])
    return centers, radii


def _hull_planes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A (F,3) unit outward normals, b (F,), hull vertices): A x + b <= 0 inside the hull of ``points``."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    return hull.equations[:, :3], hull.equations[:, 3], points[hull.vertices]


def sphere_excess(centers: np.ndarray, radii: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(K,) how far each sphere reaches outside the convex hull of ``points`` (an upper bound, exact
    when the centre lies inside the hull).

    For a convex hull H and a ball B(c, r) with c in H, the ball's farthest point from H
    lies r − depth(c) outside it, depth(c) being c's distance to H's boundary: the smallest
    facet distance. A centre outside H gets r + its distance to the nearest hull vertex (at
    least its distance to H), so the bound never understates.
    """
    A, b, v = _hull_planes(points)
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    s = (c @ A.T + b).max(axis=1)                                   # -depth inside, > 0 outside
    far = np.sqrt(((c[:, None] - v[None]) ** 2).sum(-1)).min(axis=1)
    return r + np.where(s <= 0, s, far)


def fit_within(elements: np.ndarray, max_excess: float, max_spheres: int = 64,
               where: str = "link") -> tuple[np.ndarray, np.ndarray]:
    """Spheres (centres (K,3), radii (K,)) holding every element's points, none reaching more than
    ``max_excess`` outside the elements' convex hull: a greedy cover.

    Candidate centres: a grid inside the hull, and the centroids of elements no grid point can
    hold. A candidate c may
    take radius depth(c) + max_excess (depth: its distance to the hull's boundary), so any
    sphere built from it meets the tolerance; it holds the elements whose points all lie
    within that radius. The candidate holding the most elements not yet held is taken (ties:
    the first), until every element is held; each sphere's radius is then *measured* over the
    elements it was given. Deterministic: no randomness, fixed order.
    """
    E = len(elements)
    if E == 0:
        return np.zeros((0, 3)), np.zeros(0)
    verts, inv = np.unique(elements.reshape(-1, 3), axis=0, return_inverse=True)
    inv = inv.reshape(E, _K)
    A, b, _ = _hull_planes(verts)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    step = max(max_excess / 2, float((hi - lo).max()) / 20)      # at most 20³ grid points
    axes = [np.arange(lo[i] + step / 2, hi[i], step) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)

    def holding(cand):   # (E,M): candidate m, at its allowed radius, holds element e
        depth = -(cand @ A.T + b).max(axis=1)
        cand = cand[depth >= 0]                                     # inside (a centroid on a face: depth 0)
        allowed = -(cand @ A.T + b).max(axis=1) + max_excess
        out = np.zeros((E, len(cand)), dtype=bool)
        for i in range(0, len(cand), 64):                           # chunks: E x 6 x 64 distances at a time
            d = np.sqrt(((verts[:, None] - cand[None, i:i + 64]) ** 2).sum(-1))   # (V,m)
            out[:, i:i + 64] = d[inv].max(axis=1) <= allowed[None, i:i + 64]
        return cand, out

    cand, holds = holding(grid)
    lone = ~holds.any(axis=1)
    if lone.any():   # elements no grid point can hold (at sharp corners): their centroids are candidates too
        more, more_holds = holding(elements[lone].mean(axis=1))
        cand, holds = np.concatenate([cand, more]), np.concatenate([holds, more_holds], axis=1)
    free = np.ones(E, dtype=bool)
    chosen, labels = [], np.full(E, -1)
    while free.any():
        gain = holds[free].sum(axis=0)
        m = int(np.argmax(gain))
        if gain[m] == 0:   # cannot happen for max_excess >= an element's size; say so if it does
            raise InputError(f"{where}: no sphere within max_excess={max_excess} m holds some elements "
                             f"(smaller than the elements, max_edge); raise max_excess")
        if len(chosen) == max_spheres:
            raise InputError(f"{where}: max_excess={max_excess} m needs more than max_spheres={max_spheres} "
                             f"spheres ({int(free.sum())} of {E} elements left); raise max_excess or max_spheres")
        take = free & holds[:, m]
        labels[take] = len(chosen)
        chosen.append(m)
        free &= ~take
    centers = cand[chosen]
    reach = np.linalg.norm(elements - centers[labels][:, None], axis=-1).max(axis=1)
    radii = np.array([reach[labels == k].max() for k in range(len(centers))])
    return centers, radii


def _radii(verts: np.ndarray, inv: np.ndarray, centers: np.ndarray, labels: np.ndarray):
    reach = np.sqrt(((verts[:, None] - centers[None]) ** 2).sum(-1))[inv].max(axis=1)     # (E,K)
    r = np.array([reach[labels == k, k].max() if (labels == k).any() else 0.0 for k in range(len(centers))])
    return reach, r


def _shrink(verts, inv, centers, labels, rounds: int = 10):
    """Less volume: an element that a smaller sphere already holds moves there, and the spheres it left
    are re-centred on what they keep. A round is kept only if it lowers the sum of r³."""
    reach, r = _radii(verts, inv, centers, labels)
    for _ in range(rounds):
        holds = reach <= r[None] + 1e-12                          # (E,K): sphere k already holds element e
        new = np.where(holds, r[None], np.inf).argmin(axis=1)     # the smallest sphere that holds it
        if np.array_equal(new, labels):
            break
        used = np.unique(new)
        lab = np.searchsorted(used, new)
        cen = np.stack([_minimax_center(verts[np.unique(inv[lab == k])]) for k in range(len(used))])
        reach2, r2 = _radii(verts, inv, cen, lab)
        if (r2 ** 3).sum() >= (r ** 3).sum():
            break
        centers, labels, reach, r = cen, lab, reach2, r2
    return centers, labels


def _cache_key(urdf_path: Path, link: ET.Element, files: list[Path], opts: FitOptions) -> str:
    h = hashlib.sha256()
    # the tolerance enters only when set, so the default fits keep their keys (and cache entries)
    tol = "" if opts.max_excess is None else f" excess {float(opts.max_excess)!r} max {int(opts.max_spheres)}"
    h.update(f"v{_VERSION} {opts.spheres_per_link} {opts.max_edge!r}{tol}\n".encode())
    for col in link.findall("collision"):       # origins, sizes, filenames and scales, in order
        h.update(ET.tostring(col))
    for f in files:
        h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def _mesh_files(urdf_path: Path, link: ET.Element) -> list[Path]:
    out = []
    for m in link.findall("collision/geometry/mesh"):
        p = resolve_mesh_path(m.get("filename", ""), urdf_path)
        if p is None:
            raise InputError(f"{urdf_path.name}: link {link.get('name')!r}: collision mesh "
                             f"{m.get('filename')!r} not found (looked beside {urdf_path})")
        out.append(p)
    return out


def fit_link_spheres(urdf_path, link_name: str, options: FitOptions | None = None, *,
                     cache: bool = True) -> Spheres:
    """Spheres ``[(center, radius), ...]`` in ``link_name``'s frame enclosing its collision surface.

    The URDF's ``<sphere>`` collisions come first, as they are; the fitted ones follow.
    A link with no collision geometry is an InputError naming it.
    """
    urdf_path = Path(urdf_path).resolve()
    link = _find_link(urdf_path, link_name)
    if not link.findall("collision"):
        raise InputError(f"{urdf_path.name}: link {link_name!r} has no collision geometry to fit spheres to")
    given = [((*_origin(c)[:3, 3].tolist(),), float(c.find("geometry/sphere").get("radius")))
             for c in link.findall("collision") if c.find("geometry/sphere") is not None]
    return given + fit_link(urdf_path, link, options or FitOptions(), cache)


def _find_link(urdf_path: Path, link_name: str) -> ET.Element:
    try:
        root = ET.parse(urdf_path).getroot()
    except (OSError, ET.ParseError) as e:
        raise InputError(f"cannot read URDF {urdf_path}: {e}") from e
    links = {lk.get("name"): lk for lk in root.findall("link")}
    if link_name not in links:
        raise InputError(f"{urdf_path.name}: no link {link_name!r}; links: {sorted(links)}")
    return links[link_name]


def has_fittable_geometry(link: ET.Element) -> bool:
    """Whether the link has collision geometry other than spheres (those are kept as they are)."""
    return any(c.find("geometry/sphere") is None for c in link.findall("collision"))


def fit_link(urdf_path: Path, link: ET.Element, opts: FitOptions, cache: bool = True) -> Spheres:
    """The fitted spheres of one ``<link>`` element's non-sphere collision geometry (cached)."""
    if not has_fittable_geometry(link):
        return []
    path = None
    if cache:
        key = _cache_key(urdf_path, link, _mesh_files(urdf_path, link), opts)
        path = cache_dir() / "spheres" / f"{key}.json"
        try:
            return [(tuple(c), float(r)) for c, r in json.loads(path.read_text())]
        except (OSError, ValueError, TypeError):
            pass                             # no entry yet (or a damaged one): fit again
    geo = link_geometry(urdf_path, link, opts.max_edge)
    if opts.max_excess is None:
        centers, radii = fit_elements(geo.elements, int(opts.spheres_per_link))
    else:
        centers, radii = fit_within(geo.elements, float(opts.max_excess), int(opts.max_spheres),
                                    f"{urdf_path.name}: link {link.get('name')!r}")
    # +1e-9 m: the radius is a float64 maximum; this keeps its rounding on the outside
    out = [(tuple(float(v) for v in c), float(r) + 1e-9) for c, r in zip(centers, radii)]
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps(out))
            tmp.replace(path)                    # atomic: parallel workers never read half a file
        except OSError:
            pass                             # a read-only home: fit every time
    return out


def fit_urdf_spheres(urdf_path, links=None, options: FitOptions | None = None, *,
                     cache: bool = True) -> dict[str, Spheres]:
    """``{link: spheres}`` for every link of the URDF (or those in ``links``) that has collision geometry."""
    urdf_path = Path(urdf_path).resolve()
    root = ET.parse(urdf_path).getroot()
    opts = options or FitOptions()
    wanted = None if links is None else set(links)
    return {lk.get("name"): fit_link_spheres(urdf_path, lk.get("name"), opts, cache=cache)
            for lk in root.findall("link") if lk.findall("collision") and (wanted is None or lk.get("name") in wanted)}


# ---- measuring a sphere set against the geometry (docs/results/spheres.md, tests) ------------

def outside_distance(points: np.ndarray, spheres: Spheres, chunk: int = 50_000) -> np.ndarray:
    """(P,) how far each point lies outside the union of ``spheres`` (<= 0: inside)."""
    C = np.array([c for c, _ in spheres], dtype=np.float64).reshape(-1, 3)
    R = np.array([r for _, r in spheres], dtype=np.float64)
    out = np.empty(len(points))
    for i in range(0, len(points), chunk):   # chunks: P*S distances at once would not fit for big P
        p = points[i:i + chunk]
        out[i:i + chunk] = (np.sqrt(((p[:, None] - C[None]) ** 2).sum(-1)) - R).min(axis=1)
    return out


def union_volume(spheres: Spheres, n: int = 200_000, seed: int = 0) -> float:
    """Monte Carlo volume (m³) of the union of ``spheres``: ``n`` uniform points in their bounding box."""
    C = np.array([c for c, _ in spheres], dtype=np.float64).reshape(-1, 3)
    R = np.array([r for _, r in spheres], dtype=np.float64)
    lo, hi = (C - R[:, None]).min(axis=0), (C + R[:, None]).max(axis=0)
    p = lo + np.random.default_rng(seed).random((n, 3)) * (hi - lo)
    return float((outside_distance(p, spheres) <= 0).mean() * np.prod(hi - lo))
