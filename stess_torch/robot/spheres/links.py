"""The spheres of a URDF's links: the fit of each link's collision geometry, cached on disk.

Cached per link under ``$STESS_TORCH_CACHE`` (default ``~/.cache/stess_torch``), keyed by the sha256
of the mesh files' contents, the link's collision XML and the fit parameters.
"""

from __future__ import annotations

import hashlib
import json
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import SupportsFloat

from ...errors import InputError
from ..urdf import Vector3, attribute, read_urdf
from .fit import FitOptions, fit_elements, fit_within
from .geometry import Spheres, link_geometry, mesh_not_found, resolve_mesh_path, urdf_origin

__all__ = ["cache_dir", "fit_link", "fit_link_spheres", "fit_urdf_spheres", "has_fittable_geometry"]

_VERSION = 1      # bump when the fit changes: old cache entries are then ignored


def cache_dir() -> Path:
    return Path(os.environ.get("STESS_TORCH_CACHE") or Path.home() / ".cache" / "stess_torch")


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


def _mesh_files(urdf_path: Path, link: ET.Element, package_dirs: Sequence[Path]) -> list[Path]:
    out = []
    for m in link.findall("collision/geometry/mesh"):
        p = resolve_mesh_path(m.get("filename", ""), urdf_path, package_dirs)
        if p is None:
            raise mesh_not_found(f"{urdf_path.name}: link {link.get('name')!r}", m.get("filename", ""), urdf_path)
        out.append(p)
    return out


def fit_link_spheres(urdf_path: str | Path, link_name: str, options: FitOptions | None = None, *,
                     cache: bool = True, package_dirs: Sequence[str | Path] = ()) -> Spheres:
    """Spheres ``[(center, radius), ...]`` in ``link_name``'s frame enclosing its collision surface.

    The URDF's ``<sphere>`` collisions come first, as they are; the fitted ones follow.
    A link with no collision geometry is an InputError naming it.
    """
    urdf = read_urdf(urdf_path, package_dirs)
    urdf_path = urdf.path
    links = {attribute(lk, "name", urdf_path.name): lk for lk in urdf.links()}
    if link_name not in links:
        raise InputError(f"{urdf_path.name}: no link {link_name!r}; links: {sorted(links)}")
    link = links[link_name]
    if not link.findall("collision"):
        raise InputError(f"{urdf_path.name}: link {link_name!r} has no collision geometry to fit spheres to")
    given: Spheres = []
    for c in link.findall("collision"):
        sphere = c.find("geometry/sphere")
        if sphere is not None:
            radius = float(attribute(sphere, "radius", f"{urdf_path.name}: link {link_name!r}: sphere collision"))
            given.append((_point(urdf_origin(c)[:3, 3].tolist()), radius))
    return given + fit_link(urdf_path, link, options or FitOptions(), cache, urdf.package_dirs)


def _point(values: Sequence[SupportsFloat]) -> Vector3:
    """Three numbers as a centre; ValueError where there are not three."""
    x, y, z = values
    return float(x), float(y), float(z)


def has_fittable_geometry(link: ET.Element) -> bool:
    """Whether the link has collision geometry other than spheres (those are kept as they are)."""
    return any(c.find("geometry/sphere") is None for c in link.findall("collision"))


def fit_link(urdf_path: Path, link: ET.Element, opts: FitOptions, cache: bool = True,
             package_dirs: Sequence[Path] = ()) -> Spheres:
    """The fitted spheres of one ``<link>`` element's non-sphere collision geometry (cached)."""
    if not has_fittable_geometry(link):
        return []
    path = None
    if cache:
        key = _cache_key(urdf_path, link, _mesh_files(urdf_path, link, package_dirs), opts)
        path = cache_dir() / "spheres" / f"{key}.json"
        try:
            return [(_point(c), float(r)) for c, r in json.loads(path.read_text())]
        except (OSError, ValueError, TypeError):
            pass                             # no entry yet (or a damaged one): fit again
    geo = link_geometry(urdf_path, link, opts.max_edge, package_dirs)
    if opts.max_excess is None:
        centers, radii = fit_elements(geo.elements, int(opts.spheres_per_link))
    else:
        centers, radii = fit_within(geo.elements, float(opts.max_excess), int(opts.max_spheres),
                                    f"{urdf_path.name}: link {link.get('name')!r}")
    # +1e-9 m: the radius is a float64 maximum; this keeps its rounding on the outside
    out = [(_point(c), float(r) + 1e-9) for c, r in zip(centers, radii, strict=True)]
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps(out))
            tmp.replace(path)                    # atomic: parallel workers never read half a file
        except OSError:
            pass                             # a read-only home: fit every time
    return out


def fit_urdf_spheres(urdf_path: str | Path, links: Iterable[str] | None = None,
                     options: FitOptions | None = None, *, cache: bool = True,
                     package_dirs: Sequence[str | Path] = ()) -> dict[str, Spheres]:
    """``{link: spheres}`` for every link of the URDF (or those in ``links``) that has collision geometry."""
    urdf = read_urdf(urdf_path, package_dirs)
    opts = options or FitOptions()
    wanted = None if links is None else set(links)
    names = [attribute(lk, "name", urdf.path.name) for lk in urdf.links() if lk.findall("collision")]
    return {name: fit_link_spheres(urdf.path, name, opts, cache=cache, package_dirs=urdf.package_dirs)
            for name in names if wanted is None or name in wanted}
