"""A small multilayer perceptron policy, a drop-in replacement for the RBF network.

The last layer starts at zero, so the initial output is 0 everywhere, as with
the RBF's θ = 0; the hidden layers start at PyTorch's default random init
(seeded by ``init_seed``, so two policies built alike are identical). Every
parameter acts at every state, so a learner explores all of them at once
(``local_exploration = False``).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from .base import DEFAULT_DTYPE, Policy

_ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "softplus": nn.Softplus, "sigmoid": nn.Sigmoid}


class MLPPolicy(Policy):
    """``MLPPolicy(in_dim, out_dim, hidden=(64, 64), activation="tanh", output_scale=1.0)``.

    y(x) = output_scale · net((x − input_shift) / input_scale). ``input_shift``
    and ``input_scale`` (float or (in_dim,), default 0 and 1) bring states in
    metres to order one, e.g. the centre and half-size of the search box.
    """

    local_exploration = False

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        hidden: Sequence[int] = (64, 64),
        activation: str = "tanh",
        output_scale: float = 1.0,
        *,
        input_shift=None,
        input_scale=None,
        init_seed: int = 0,
        dtype: torch.dtype = DEFAULT_DTYPE,
    ):
        super().__init__(in_dim, out_dim)
        if activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}")
        widths = [int(h) for h in hidden]
        if any(h < 1 for h in widths):
            raise ValueError(f"hidden widths must be >= 1, got {list(hidden)}")
        self.output_scale = float(output_scale)

        # Seed only this construction, leaving the global RNG stream as it was.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(init_seed)
            layers: list[nn.Module] = []
            prev = self.in_dim
            for h in widths:
                layers += [nn.Linear(prev, h, dtype=dtype), _ACTIVATIONS[activation]()]
                prev = h
            last = nn.Linear(prev, self.out_dim, dtype=dtype)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        self.net = nn.Sequential(*layers, last)

        self.register_buffer("input_shift", self._per_input(input_shift, 0.0, "input_shift", dtype))
        scale = self._per_input(input_scale, 1.0, "input_scale", dtype)
        if not (scale > 0).all():
            raise ValueError(f"input_scale must be positive, got {scale.tolist()}")
        self.register_buffer("input_scale", scale)

    def _per_input(self, value, default: float, name: str, dtype) -> torch.Tensor:
        t = torch.as_tensor(default if value is None else value, dtype=dtype).reshape(-1)
        if t.numel() == 1:
            t = t.expand(self.in_dim).clone()
        if t.numel() != self.in_dim:
            raise ValueError(f"{name} must be a float or have shape ({self.in_dim},), got {tuple(t.shape)}")
        return t

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.output_scale * self.net((x - self.input_shift) / self.input_scale)

    def output_index(self) -> torch.Tensor:
        # Only the last layer's rows belong to one output; hidden layers feed all of them.
        pieces = []
        last = self.net[-1]
        for p in self.parameters():
            if p is last.weight:
                pieces.append(torch.arange(self.out_dim, device=p.device).repeat_interleave(p.shape[1]))
            elif p is last.bias:
                pieces.append(torch.arange(self.out_dim, device=p.device))
            else:
                pieces.append(torch.full((p.numel(),), -1, dtype=torch.long, device=p.device))
        return torch.cat(pieces)
