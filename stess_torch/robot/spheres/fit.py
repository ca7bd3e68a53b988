"""The fit: spheres whose union holds every point of a link's elements (``fit_elements``, ``fit_within``).

Only how tight the spheres are is decided here, never whether they enclose: each radius is measured
over the elements given to its sphere.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from ...errors import InputError
from .geometry import ELEMENT_POINTS

__all__ = ["FitOptions", "fit_elements", "fit_within", "sphere_excess"]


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

    def __post_init__(self) -> None:
        for key in ("spheres_per_link", "max_spheres"):   # counts: 2.5 must not become 2
            k = getattr(self, key)
            if isinstance(k, bool) or not isinstance(k, numbers.Integral) or k < 1:
                raise InputError(f"{key} must be an integer >= 1, got {k!r}")
        if not self.max_edge > 0:
            raise InputError(f"max_edge must be > 0, got {self.max_edge}")
        x = self.max_excess
        if x is not None and (isinstance(x, bool) or not isinstance(x, (int, float)) or not x > 0):
            raise InputError(f"max_excess must be a positive number of metres or None, got {x!r}")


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
    labels: np.ndarray = np.full(E, -1)   # no cluster yet: the first pass never equals it
    # elements share their points: work on the distinct points, elements index them
    verts, inv = np.unique(elements.reshape(-1, 3), axis=0, return_inverse=True)
    inv = inv.reshape(E, ELEMENT_POINTS)
    for _ in range(12):
        # reach[e,k]: the radius sphere k needs to hold element e
        d = ((verts[:, None] - centers[None]) ** 2).sum(-1)                     # (V,K)
        reach = d[inv].max(axis=1)                                             # (E,K)
        new = reach.argmin(axis=1)
        if np.array_equal(new, labels):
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
    inv = inv.reshape(E, ELEMENT_POINTS)
    A, b, _ = _hull_planes(verts)
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    step = max(max_excess / 2, float((hi - lo).max()) / 20)      # at most 20³ grid points
    axes = [np.arange(lo[i] + step / 2, hi[i], step) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)

    # (E,M): candidate m, at its allowed radius, holds element e
    def holding(cand: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    chosen: list[int] = []
    labels = np.full(E, -1)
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


def _radii(verts: np.ndarray, inv: np.ndarray, centers: np.ndarray,
           labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(reach (E,K): the radius sphere k needs to hold element e, r (K,): each sphere's radius over its elements)."""
    reach = np.sqrt(((verts[:, None] - centers[None]) ** 2).sum(-1))[inv].max(axis=1)     # (E,K)
    r = np.array([reach[labels == k, k].max() if (labels == k).any() else 0.0 for k in range(len(centers))])
    return reach, r


def _shrink(verts: np.ndarray, inv: np.ndarray, centers: np.ndarray, labels: np.ndarray,
            rounds: int = 10) -> tuple[np.ndarray, np.ndarray]:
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
