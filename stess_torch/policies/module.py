"""Any ``nn.Module`` as a policy: a user's own network behind the :class:`Policy` interface.

The learners see only the flat parameter vector and ``forward_flat``, which the
base class derives from the module's parameters, so wrapping is all a network
mapping (B, in_dim) states to (B, out_dim) velocities needs. Every parameter
acts at every state (``local_exploration = False``), as for an MLP.
"""

from __future__ import annotations

import torch
from torch import nn

from ..errors import InputError
from .base import Policy

__all__ = ["ModulePolicy"]


class ModulePolicy(Policy):
    """``ModulePolicy(module, in_dim, out_dim)``: π(x) = module(x), checked to give (B, out_dim).

    The module's parameters are the policy's (state_dict keys ``module.*``); it is
    evaluated in the policy's dtype (float64 unless the module is built otherwise).
    """

    local_exploration = False

    def __init__(self, module: nn.Module, in_dim: int, out_dim: int) -> None:
        if not isinstance(module, nn.Module):
            raise InputError(f"ModulePolicy wraps a torch.nn.Module, got a {type(module).__name__}")
        super().__init__(in_dim, out_dim)
        self.module = module

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.module(x)
        if not isinstance(y, torch.Tensor) or tuple(y.shape) != (x.shape[0], self.out_dim):
            got = tuple(y.shape) if isinstance(y, torch.Tensor) else type(y).__name__
            raise InputError(f"ModulePolicy: {type(self.module).__name__} maps states {tuple(x.shape)} to {got}, "
                             f"expected ({x.shape[0]}, {self.out_dim})")
        return y
