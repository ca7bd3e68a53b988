"""The action check both environments share: the lowest level's command as a (1, D) tensor."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import torch
from gymnasium import spaces

from ..errors import InputError


def command_from_action(action: npt.ArrayLike, space: spaces.Box, env: str) -> torch.Tensor:
    """(1, D) float64 command from a Gymnasium action.

    A wrong size or a non-finite entry raises (a NaN must never reach the
    cascade). Finite values outside ``space`` are clipped to it, as Gymnasium
    wrappers do for a Box: RL policies with Gaussian heads emit such actions
    routinely, and the bound is the command limit the env documents.
    """
    a = np.asarray(action, dtype=np.float64).reshape(-1)
    if a.shape != space.shape or not np.isfinite(a).all():
        raise InputError(f"{env}: action must be {space.shape[0]} finite numbers, got {action!r}")
    return torch.as_tensor(np.clip(a, space.low, space.high), dtype=torch.float64).unsqueeze(0)
