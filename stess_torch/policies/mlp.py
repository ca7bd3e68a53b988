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

from ..errors import InputError
from .base import DEFAULT_DTYPE, Policy, TensorLike

_ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "softplus": nn.Softplus, "sigmoid": nn.Sigmoid}


class MLPPolicy(Policy):
    """``MLPPolicy(in_dim, out_dim, hidden=(64, 64), activation="tanh", output_scale=1.0)``.

    y(x) = output_scale · net((x − input_shift) / input_scale). ``input_shift``
    and ``input_scale`` (float or (in_dim,), default 0 and 1) bring states in
    metres to order one, e.g. the centre and half-size of the search box.
    """

    local_exploration = False
    input_shift: torch.Tensor   # buffers (in_dim,), registered in __init__
    input_scale: torch.Tensor

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        hidden: Sequence[int] = (64, 64),
        activation: str = "tanh",
        output_scale: float = 1.0,
        *,
        input_shift: TensorLike | None = None,
        input_scale: TensorLike | None = None,
        init_seed: int = 0,
        dtype: torch.dtype = DEFAULT_DTYPE,
    ) -> None:
        super().__init__(in_dim, out_dim)
        if activation not in _ACTIVATIONS:
            raise InputError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}")
        widths = [int(h) for h in hidden]
        if any(h < 1 for h in widths):
            raise InputError(f"hidden widths must be >= 1, got {list(hidden)}")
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
            raise InputError(f"input_scale must be positive, got {scale.tolist()}")
        self.register_buffer("input_scale", scale)

    def _per_input(self, value: TensorLike | None, default: float, name: str, dtype: torch.dtype) -> torch.Tensor:
        t = torch.as_tensor(default if value is None else value, dtype=dtype).reshape(-1)
        if t.numel() == 1:
            t = t.expand(self.in_dim).clone()
        if t.numel() != self.in_dim:
            raise InputError(f"{name} must be a float or have shape ({self.in_dim},), got {tuple(t.shape)}")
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


class ContextMLPPolicy(MLPPolicy):
    """An MLP conditioned on a task context: ė* = π([x, c]) for a state x (d) and a context c (k).

    ``ContextMLPPolicy(state_dim, context_dim, out_dim, relative=True, bounded=True, ...)``; the
    policy's input is [x, c] (in_dim = d + k). With ``relative`` (needs k == d, e.g. a target
    in the state's coordinates) the net also sees c − x, so "move towards c" is one linear
    map. With ``bounded`` the output is output_scale·tanh(net): commands stay within
    ±output_scale whatever the context (still 0 at start). ``state_shift``/``state_scale``
    normalise x and c alike (both are positions in the same coordinates).
    """

    def __init__(self, state_dim: int, context_dim: int, out_dim: int, hidden: Sequence[int] = (64, 64),
                 activation: str = "tanh", output_scale: float = 1.0, *, relative: bool = True,
                 bounded: bool = True, state_shift: TensorLike | None = None, state_scale: TensorLike | None = None,
                 init_seed: int = 0, dtype: torch.dtype = DEFAULT_DTYPE) -> None:
        d, k = int(state_dim), int(context_dim)
        if relative and d != k:
            raise InputError(f"relative=True needs context_dim == state_dim, got {k} and {d}")
        feat = d + k + (d if relative else 0)
        shift = torch.zeros(d, dtype=dtype) if state_shift is None else torch.as_tensor(state_shift, dtype=dtype)
        scale = torch.ones(d, dtype=dtype) if state_scale is None else torch.as_tensor(state_scale, dtype=dtype)
        shift, scale = shift.reshape(-1).expand(d), scale.reshape(-1).expand(d)
        shifts = [shift, shift] + ([torch.zeros(d, dtype=dtype)] if relative else [])
        scales = [scale, scale] + ([scale] if relative else [])
        super().__init__(feat, out_dim, hidden=hidden, activation=activation, output_scale=output_scale,
                         input_shift=torch.cat(shifts), input_scale=torch.cat(scales), init_seed=init_seed, dtype=dtype)
        # The Policy interface sees [x, c]; the features are built in _forward.
        self.in_dim = d + k
        self.state_dim, self.context_dim = d, k
        self.relative, self.bounded = bool(relative), bool(bounded)

    def _forward(self, xc: torch.Tensor) -> torch.Tensor:
        x, c = xc[:, :self.state_dim], xc[:, self.state_dim:]
        f = torch.cat([x, c, c - x], dim=1) if self.relative else xc
        y = self.net((f - self.input_shift) / self.input_scale)
        return self.output_scale * (torch.tanh(y) if self.bounded else y)
