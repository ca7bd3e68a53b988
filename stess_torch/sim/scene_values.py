"""Checked values of a scene: finite vectors, unit quaternions, joint name -> value maps."""

from __future__ import annotations

import math

import torch

from ..errors import InputError

__all__ = ["floats", "unit_quaternion", "joint_values"]


def joint_values(value, key: str) -> dict[str, float]:
    if not isinstance(value, dict):
        raise InputError(f"scene.json {key} must be a dict joint name -> value, got {type(value).__name__}")
    out = {}
    for name, v in value.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise InputError(f"scene.json {key}[{name!r}] must be a finite number, got {v!r}")
        out[str(name)] = float(v)
    return out


def floats(value, name: str, size: int) -> tuple[float, ...]:
    t = torch.as_tensor(value, dtype=torch.float64).reshape(-1)
    if t.numel() != size:
        raise InputError(f"Scene.{name} must have {size} elements, got shape {tuple(torch.as_tensor(value).shape)}")
    if not torch.isfinite(t).all():
        raise InputError(f"Scene.{name} must be finite, got {t.tolist()}")
    return tuple(t.tolist())


def unit_quaternion(value, name: str) -> tuple[float, ...]:
    """(x, y, z, w) normalised; refuses one whose norm is not 1 to 1e-6 (a typo, not rounding)."""
    quat = floats(value, name, 4)
    norm = math.sqrt(sum(c * c for c in quat))
    if abs(norm - 1.0) > 1e-6:
        raise InputError(f"{name} must be a unit quaternion (x, y, z, w), got norm {norm:.6g}")
    return tuple(c / norm for c in quat)
