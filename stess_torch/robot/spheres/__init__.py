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

from .fit import FitOptions, fit_elements, fit_within, sphere_excess
from .geometry import LinkGeometry, Spheres, link_geometry, resolve_mesh_path, urdf_origin
from .links import cache_dir, fit_link, fit_link_spheres, fit_urdf_spheres, has_fittable_geometry
from .measure import outside_distance, union_volume

__all__ = ["FitOptions", "LinkGeometry", "Spheres", "link_geometry", "fit_elements", "fit_link", "fit_link_spheres",
           "fit_urdf_spheres", "has_fittable_geometry", "resolve_mesh_path", "cache_dir", "fit_within",
           "sphere_excess", "outside_distance", "union_volume", "urdf_origin"]
