"""Devices: the configured one, and a built experiment setup (robot, tasks, scene, closures) carried to it."""

from __future__ import annotations

import torch

from ..errors import ConfigError
from ..robot import Robot


def resolve_device(name) -> torch.device:
    """``device=`` as a torch.device; a ConfigError for a bad name or a CUDA device torch cannot see."""
    try:
        device = torch.device(str(name))
    except RuntimeError as e:
        raise ConfigError(f"device={name!r} is not a torch device ({e}); use cpu or cuda") from e
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={name!r} but torch finds no CUDA GPU (torch.cuda.is_available() is False); "
                          "use device=cpu")
    return device


def tensors_to(obj, device=None, dtype=None, _memo=None):
    """``obj`` with every tensor reachable from it (our own objects, lists, dicts) on ``device``.

    The setup's tasks keep their constants (limits, directions, obstacles) as
    plain tensor attributes; this carries a whole hierarchy to the GPU without
    every class needing a ``.to``. Our objects are changed in place; tensors,
    geometry primitives (frozen) and robots (``Robot.to``, one copy shared by
    every reference) are replaced; objects from other packages are left alone.
    ``dtype`` (optional) converts floating tensors too.
    """
    memo = {} if _memo is None else _memo
    if id(obj) in memo:
        return memo[id(obj)]
    memo[id(obj)] = obj   # cycles end here

    def again(v):
        return tensors_to(v, device, dtype, memo)

    if isinstance(obj, torch.Tensor):
        out = obj.to(device=device, dtype=dtype if dtype is not None and obj.is_floating_point() else None)
    elif isinstance(obj, (Robot, torch.nn.Module)):
        out = obj.to(device=device, dtype=dtype)
    elif isinstance(obj, list):
        obj[:] = [again(v) for v in obj]
        out = obj
    elif isinstance(obj, tuple):
        vals = [again(v) for v in obj]
        out = type(obj)(*vals) if hasattr(obj, "_fields") else type(obj)(vals)
    elif isinstance(obj, dict):
        for k in list(obj):
            obj[k] = again(obj[k])
        out = obj
    elif callable(obj) and getattr(obj, "__closure__", None) and (obj.__module__ or "").startswith("stess_torch"):
        for cell in obj.__closure__:   # e.g. a setup's to_state closes over its plane's axes
            try:
                cell.cell_contents = again(cell.cell_contents)
            except ValueError:          # an empty cell
                pass
        out = obj
    elif not (type(obj).__module__ or "").startswith("stess_torch"):
        out = obj
    elif hasattr(obj, "signed_distance") and hasattr(obj, "to"):   # a geometry primitive
        out = obj.to(device=device, dtype=dtype)
    else:
        for k, v in list(vars(obj).items()) if hasattr(obj, "__dict__") else []:
            new = again(v)
            if new is not v:
                object.__setattr__(obj, k, new)
        out = obj
    memo[id(obj)] = out
    return out
