"""Pictures of a PyBullet world: a camera by yaw, pitch and distance (or by matrices), the software renderer."""

from __future__ import annotations

import numpy as np
import pybullet as pb

from ..errors import InputError

__all__ = ["DEFAULT_CAMERA", "camera_image"]

DEFAULT_CAMERA = {"target": (0.3, -0.15, 0.3), "distance": 1.3, "yaw": 50.0, "pitch": -20.0, "fov": 60.0}


def camera_image(cid: int, width: int, height: int, camera: dict | None = None) -> np.ndarray:
    """RGB image (height, width, 3) uint8 of client ``cid`` (software renderer: no display needed).

    ``camera``: keys of :data:`DEFAULT_CAMERA` (target, distance, yaw, pitch,
    fov in degrees) to override, or ``{"view": 16 floats, "projection": 16 floats}``.
    """
    cam = dict(DEFAULT_CAMERA, **(camera or {}))
    unknown = sorted(set(cam) - set(DEFAULT_CAMERA) - {"view", "projection"})
    if unknown:
        raise InputError(f"unknown camera keys {unknown}; use {sorted(DEFAULT_CAMERA)} or view/projection")
    view = cam.get("view") or pb.computeViewMatrixFromYawPitchRoll(
        cameraTargetPosition=cam["target"], distance=cam["distance"], yaw=cam["yaw"], pitch=cam["pitch"],
        roll=0.0, upAxisIndex=2, physicsClientId=cid)
    proj = cam.get("projection") or pb.computeProjectionMatrixFOV(
        fov=cam["fov"], aspect=width / height, nearVal=0.01, farVal=20.0, physicsClientId=cid)
    img = pb.getCameraImage(int(width), int(height), viewMatrix=view, projectionMatrix=proj,
                            renderer=pb.ER_TINY_RENDERER, physicsClientId=cid)
    rgba = np.asarray(img[2], dtype=np.uint8).reshape(int(height), int(width), 4)
    return np.ascontiguousarray(rgba[..., :3])
