"""Measuring a sphere set against the geometry (docs/results/spheres.md, tests)."""

from __future__ import annotations

import numpy as np

from .geometry import Spheres

__all__ = ["outside_distance", "union_volume"]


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
