"""Constant tensors of the control step built once, not at every step.

At B=1 a step's cost is the number of small tensor ops, so a bound interval or an
identity Jacobian that ``torch.full``/``torch.eye`` would build again at every step
is built once per (key, dtype, device) here and shared: the same values, so the
same results bit for bit. They are made outside inference mode and without grad,
so that a step in any mode (inference, no_grad, the differentiable path) can use
them. Callers must not modify them in place (nothing in the package does).
"""

from __future__ import annotations

import torch

_CACHE: dict = {}


def constant(key, like: torch.Tensor, make) -> torch.Tensor:
    """``make(dtype, device)``, built once per ``key`` and ``like``'s dtype and device."""
    k = (key, like.dtype, like.device)
    t = _CACHE.get(k)
    if t is None:
        with torch.inference_mode(False), torch.no_grad():
            t = make(like.dtype, like.device)
        _CACHE[k] = t
    return t
