"""What the viewer measures from a run: the binding clearance pair, clearance along a roll-out, kernel
positions in the world, the box a first camera frames."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from ..geometry import Box, Sphere, quaternion_to_matrix
from ..robot import Robot
from ..sim.scene import Scene

if TYPE_CHECKING:   # annotations only
    from ..experiments.grasp import GraspSetup
    from ..experiments.reach import ReachSetup


def _world(scene: Scene, centers: torch.Tensor) -> torch.Tensor:
    """Points (..., 3) in the robot root frame, in the world frame."""
    R = quaternion_to_matrix(list(scene.base_orientation)).to(centers)
    return centers @ R.T + torch.tensor(scene.base_position, dtype=centers.dtype)


def binding_pair(robot: Robot, scene: Scene, centers: torch.Tensor) -> dict[str, Any] | None:
    """The sphere–obstacle pair of smallest clearance for sphere centres (S,3) in the robot root frame.

    Returns {clearance, sphere, link, obstacle, p_sphere, p_obstacle} (points in the world
    frame: the sphere's surface point and the obstacle's closest point), or None without
    spheres or obstacles.
    """
    if not scene.obstacles or centers.numel() == 0:
        return None
    c = _world(scene, centers)
    r = robot.sphere_radii.to(c)
    best: tuple[float, int, str] | None = None
    for name, prim in scene.obstacles.items():
        d = prim.signed_distance(c) - r
        i = int(d.argmin())
        if best is None or float(d[i]) < best[0]:
            best = (float(d[i]), i, name)
    assert best is not None   # at least one obstacle (checked above)
    clear, i, name = best
    prim = scene.obstacles[name]
    ci = c[i:i + 1]
    grad = prim.distance_gradient(ci)[0]
    sd = float(prim.signed_distance(ci)[0])
    return {"clearance": clear, "sphere": i, "link": robot.collision_spheres[i].link, "obstacle": name,
            "p_sphere": (c[i] - float(r[i]) * grad).numpy(), "p_obstacle": (c[i] - sd * grad).numpy()}



def clearance_along(robot: Robot, scene: Scene, q: np.ndarray) -> np.ndarray:
    """(T,) smallest sphere–obstacle clearance (m) at each configuration of q (T,n); NaN without
    spheres or obstacles. One FK batch for the whole roll-out."""
    if not scene.obstacles or not robot.collision_spheres:
        return np.full(len(q), np.nan)
    with torch.no_grad():
        kin = robot.kinematics(torch.as_tensor(np.asarray(q), dtype=torch.float64))
        c = _world(scene, kin.sphere_centers())                    # (T,S,3)
        r = robot.sphere_radii.to(c)
        flat = c.reshape(-1, 3)
        d = torch.stack([prim.signed_distance(flat).reshape(c.shape[:2]) - r for prim in scene.obstacles.values()])
    return d.amin(dim=(0, 2)).numpy()


def arm_points(robot: Robot, scene: Scene, q: np.ndarray, most: int = 64) -> np.ndarray:
    """World points (K,3) the arm reaches along configurations q (N,n): its link origins and the extremes of
    its collision spheres, at most ``most`` configurations (evenly spaced)."""
    q = np.asarray(q)[:: max(1, len(q) // most)]
    with torch.no_grad():
        kin = robot.kinematics(torch.as_tensor(q, dtype=torch.float64))
        links = torch.stack([kin.transform(link)[:, :3, 3] for link in robot.link_names], 1).reshape(-1, 3)
        parts = [links]
        if robot.collision_spheres:
            c, r = kin.sphere_centers(), robot.sphere_radii.to(torch.float64)[None, :, None]
            parts += [(c - r).reshape(-1, 3), (c + r).reshape(-1, 3)]
    return _world(scene, torch.cat(parts)).numpy()


def kernel_points(setup: ReachSetup | GraspSetup, centers: torch.Tensor) -> np.ndarray | None:
    """(N,3) world positions of RBF kernel centres given in the setup's policy-state coordinates.

    Reach with a projection plane: origin + c_u·u + c_v·v; 3-D states (3-D reach, the
    grasp toy's x, y, z): the centres themselves; the box grasp's (x, y): at the height
    of the envelope's plane. None where the state is not a position (no way to draw it).
    """
    c = centers.detach().to(torch.float64)
    frame = getattr(setup, "plane_frame", None)
    if frame is not None and c.shape[1] == 2:
        origin, u, v = frame
        return (origin + c[:, :1] * u + c[:, 1:2] * v).numpy()
    if c.shape[1] == 3:
        return c.numpy()
    envelope = getattr(setup, "envelope", None)
    if c.shape[1] == 2 and envelope is not None and getattr(envelope, "plane_height", None) is not None:
        return torch.cat([c, torch.full((len(c), 1), float(envelope.plane_height), dtype=c.dtype)], 1).numpy()
    return None


def scene_bounds(scene: Scene, points: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) corners of the box holding ``points`` (each (..., 3), world frame: the arm's spheres, traces,
    kernels) and the scene's bounded obstacles, objects and target (planes and cylinders are unbounded)."""
    parts = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in points if np.size(p)]
    prims = list(scene.obstacles.values()) + [p for o in scene.objects.values() for p in o.world_parts().values()]
    for prim in prims:
        if isinstance(prim, Box):
            assert prim.rotation is not None   # Box.__post_init__ sets it
            signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
            corners = (signs * prim.half_extents.numpy()) @ prim.rotation.numpy().T + prim.center.numpy()
            parts.append(corners)
        elif isinstance(prim, Sphere):
            parts.append(prim.center.numpy()[None] + float(prim.radius) * np.array([[-1.0] * 3, [1.0] * 3]))
    if scene.target is not None:
        parts.append(scene.target.numpy().reshape(1, 3))
    if not parts:
        return np.zeros(3), np.zeros(3)
    allp = np.concatenate(parts)
    return allp.min(0), allp.max(0)


def camera_pose(lo: np.ndarray, hi: np.ndarray, fov: float, direction: Sequence[float] = (0.45, -0.62, 0.28)
                ) -> tuple[np.ndarray, np.ndarray]:
    """(position, look_at) of a camera along ``direction`` from the box's centre that holds the box's
    bounding sphere in its vertical field of view ``fov`` (rad; the horizontal one is wider on a screen)."""
    centre = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.05)
    d = np.asarray(direction, dtype=np.float64)
    d /= np.linalg.norm(d)
    # 0.85: the bounding sphere of a box is larger than what the box shows from any side.
    return centre + d * radius / np.sin(fov / 2) * 0.85, centre
