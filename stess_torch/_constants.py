"""Tensors of the control step built once, not at every step.

At B=1 a step's cost is the number of small tensor ops, so a bound interval or an
identity Jacobian that ``torch.full``/``torch.eye`` would build again at every step
is built once per (key, dtype, device) here and shared (``constant``), and a tensor
derived from an object's own tensors (its limits in the step's dtype, say) is kept
on the object until one of them is replaced or changed in place (``derived``): the
same values, so the same results bit for bit. Both are made outside inference mode
and without grad, so that a step in any mode (inference, no_grad, the differentiable
path) can use them. Callers must not modify them in place (nothing in the package does).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any, TypeVar

import torch

T = TypeVar("T")

# (key, dtype, device) -> what ``make`` built: a tensor, or a tuple of them (a task's interval)
_CACHE: dict[tuple[Hashable, torch.dtype, torch.device], Any] = {}


def constant(key: Hashable, like: torch.Tensor, make: Callable[[torch.dtype, torch.device], T]) -> T:
    """``make(dtype, device)``, built once per ``key`` and ``like``'s dtype and device."""
    k = (key, like.dtype, like.device)
    t = _CACHE.get(k)
    if t is None:
        with torch.inference_mode(False), torch.no_grad():
            t = make(like.dtype, like.device)
        _CACHE[k] = t
    return t


def _version(t: torch.Tensor) -> int:
    return 0 if t.is_inference() else t._version   # inference tensors keep no version counter


def derived(owner: object, name: str, sources: tuple[torch.Tensor, ...], like: torch.Tensor,
            make: Callable[[], T]) -> T:
    """``make()``, kept in ``owner.__dict__[name]`` while every tensor of ``sources`` is the same
    object at the same version and ``like`` has the same dtype and device."""
    versions = tuple(_version(t) for t in sources)
    kept = owner.__dict__.get(name)
    if (kept is None or kept[1] != versions or kept[2] != like.dtype or kept[3] != like.device
            or any(a is not b for a, b in zip(kept[0], sources, strict=True))):   # equal lengths: versions match
        with torch.inference_mode(False), torch.no_grad():
            kept = (sources, versions, like.dtype, like.device, make())
        owner.__dict__[name] = kept
    return kept[4]
