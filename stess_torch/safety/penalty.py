"""Reward penalty: the unconstrained env with ``reward − w·cost`` (the simplest safe-RL baseline).

Guarantees nothing per step: the cost only shapes what the learner prefers, so how much
cost a policy accepts depends on ``w`` against the task reward (too small: it cuts through
the obstacle; too large: it never approaches the target), and cost is paid during training.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError

__all__ = ["check_weight", "penalized"]


def check_weight(weight: object) -> float:
    """``weight`` as a finite float >= 0, else an InputError naming ``safety_options.weight``."""
    try:
        w = float(weight)   # type: ignore[arg-type]  # checked right here
    except (TypeError, ValueError):
        raise InputError(f"safety_options.weight must be a number >= 0, got {weight!r}") from None
    if not np.isfinite(w) or w < 0:
        raise InputError(f"safety_options.weight must be a finite number >= 0, got {weight!r}")
    return w


def penalized(reward: np.ndarray, cost: np.ndarray, weight: float) -> np.ndarray:
    """reward − weight·cost, elementwise."""
    return reward - weight * cost
