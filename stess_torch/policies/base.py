"""The Policy interface: a state x (B, d_in) mapped to a desired task velocity ė* (B, D).

Learners never look inside a policy. They work on its flat parameter vector
(``get_flat`` / ``set_flat``, ordered as ``named_parameters()``), evaluate it
with parameters of their own (``forward_flat``), and ask which parameters are
*active* at a state (``exploration_groups`` / ``active_group`` /
``exploration_mask``). A local policy (an RBF network) answers "the rows of the
most active kernel"; a global one (an MLP) answers "everything". That is all
PoWER needs to explore the same way on either.

Inputs may be a batch (B, d_in) or a single state (d_in,); the output follows
(B, D) or (D,). Parameters are float64 unless a policy is built otherwise.
"""

from __future__ import annotations

import numpy.typing as npt
import torch
from torch import nn
from torch.func import functional_call

from ..errors import InputError

DEFAULT_DTYPE = torch.float64

#: States, parameters or rates as given: a tensor, or anything ``torch.as_tensor`` reads.
TensorLike = torch.Tensor | npt.ArrayLike


class Policy(nn.Module):
    """Base class of the operational-space policies ė* = π(x; θ).

    ``Policy(in_dim, out_dim)``: subclasses call ``super().__init__(in_dim, out_dim)``
    (both >= 1; kept as ``self.in_dim``, ``self.out_dim``), then register their
    parameters, and implement ``_forward(x)`` for a batch ``x (B, in_dim)``. They
    may override ``exploration_groups``/``active_group`` (local exploration) and
    ``forward_flat`` (a faster evaluation with explicit parameters). A plain
    ``nn.Module`` becomes a policy through :class:`~stess_torch.policies.ModulePolicy`.
    """

    #: True when only part of θ acts at a state (PoWER then perturbs and credits
    #: the active group per step); False when every parameter acts everywhere.
    local_exploration: bool = False

    def __init__(self, in_dim: int, out_dim: int) -> None:
        super().__init__()
        if int(in_dim) < 1 or int(out_dim) < 1:
            raise InputError(f"in_dim and out_dim must be >= 1, got in_dim={in_dim}, out_dim={out_dim}")
        self.in_dim = int(in_dim)
        self.out_dim = int(out_dim)

    # ----------------------------------------------------------------- evaluation
    def forward(self, x: TensorLike) -> torch.Tensor:
        """ė* at x: (B, in_dim) -> (B, out_dim), or (in_dim,) -> (out_dim,)."""
        xb, single = self._check_input(x)
        y = self._forward(xb)
        return y[0] if single else y

    def _forward(self, x: torch.Tensor) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def forward_flat(self, x: TensorLike, theta: TensorLike) -> torch.Tensor:
        """π(x; theta) without touching the module's own parameters.

        ``theta`` is (P,) (one parameter vector for every state) or (B, P) (one
        per state, as local exploration needs). Shapes of x as in ``forward``.
        """
        xb, single = self._check_input(x)
        th = self._check_theta(theta, xb.shape[0])
        if th.dim() == 1:
            y = functional_call(self, self._unflatten(th), (xb,))
        else:
            # Generic fallback: one functional call per state. Subclasses with
            # structure (RBFPolicy) override this with a batched formula.
            y = torch.cat(
                [functional_call(self, self._unflatten(th[b]), (xb[b : b + 1],)) for b in range(xb.shape[0])]
            )
        return y[0] if single else y

    # ----------------------------------------------------------- flat parameters
    def _first_tensor(self) -> torch.Tensor | None:
        # Asked at every control step: the first tensor, without listing them all. A module's own
        # parameters come first in parameters(): read them without its generator when there are any.
        for t in self._parameters.values():
            if t is not None:
                return t
        for p in self.parameters():
            return p
        for b in self.buffers():
            return b
        return None

    @property
    def dtype(self) -> torch.dtype:
        t = self._first_tensor()
        return DEFAULT_DTYPE if t is None else t.dtype

    @property
    def device(self) -> torch.device:
        t = self._first_tensor()
        return torch.device("cpu") if t is None else t.device

    @property
    def n_params(self) -> int:
        """P, the length of the flat parameter vector."""
        return sum(p.numel() for p in self.parameters())

    def get_flat(self) -> torch.Tensor:
        """A copy of all trainable parameters as one (P,) vector (``named_parameters`` order)."""
        params = [p.detach().reshape(-1) for p in self.parameters()]
        if not params:
            return torch.zeros(0, dtype=self.dtype, device=self.device)
        return torch.cat(params).clone()

    def set_flat(self, theta: TensorLike) -> None:
        """Overwrite all trainable parameters from a (P,) vector (inverse of ``get_flat``)."""
        th = self._check_theta(theta)
        if th.dim() != 1:
            raise InputError(f"set_flat expects theta of shape ({self.n_params},), got {tuple(th.shape)}")
        with torch.no_grad():
            start = 0
            for p in self.parameters():
                p.copy_(th[start : start + p.numel()].view_as(p))
                start += p.numel()

    # ------------------------------------------------------- exploration structure
    @property
    def n_groups(self) -> int:
        """Number of parameter groups that can be active on their own (1 for a global policy)."""
        return 1

    def exploration_groups(self) -> torch.Tensor:
        """(P,) long: the group of each flat parameter. Default: one group holding all."""
        return torch.zeros(self.n_params, dtype=torch.long, device=self.device)

    def active_group(self, x: TensorLike) -> torch.Tensor:
        """(B,) long (or () for a single state): the group active at each state."""
        xb, single = self._check_input(x)
        g = torch.zeros(xb.shape[0], dtype=torch.long, device=self.device)
        return g[0] if single else g

    def explore(self, x: torch.Tensor, base: torch.Tensor, noise: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """One roll-out step of PoWER's time-invariant exploration: (π(x_b; θ_b), active group (B,)).

        x (B, in_dim); base (B, P); noise (B, P) or None. θ_b = base_b plus the
        noise on the parameters of the group active at x_b (a local policy) or
        on all of them (a global one).
        """
        active = self.active_group(x)
        if noise is None:
            theta = base
        elif self.local_exploration:
            theta = base + (self.exploration_groups().unsqueeze(0) == active.unsqueeze(1)).to(noise.dtype) * noise
        else:
            theta = base + noise
        return self.forward_flat(x, theta), active

    def exploration_mask(self, x: TensorLike) -> torch.Tensor:
        """(B, P) bool (or (P,)): which parameters are active at each state."""
        groups = self.exploration_groups()
        active = self.active_group(x)
        return groups == active.unsqueeze(-1)

    def output_index(self) -> torch.Tensor:
        """(P,) long: the output dimension a parameter belongs to, or -1 if it feeds several.

        Lets a learner map a per-output exploration rate γ_d onto θ.
        """
        return torch.full((self.n_params,), -1, dtype=torch.long, device=self.device)

    def per_parameter(self, values: TensorLike, name: str = "value") -> torch.Tensor:
        """(P,) float64 on the CPU from a float, a (D,) per-output or a (P,) per-parameter ``values``.

        Per output goes through ``output_index``; a parameter feeding several outputs gets their mean.
        (When D == P the per-output reading is used.)
        """
        v = torch.as_tensor(values, dtype=torch.float64).reshape(-1).cpu()
        P, D = self.n_params, self.out_dim
        if v.numel() == 1:
            return v.expand(P).clone()
        if v.numel() == D:
            idx = self.output_index().cpu()
            return torch.where(idx >= 0, v[idx.clamp(min=0)], v.mean())
        if v.numel() == P:
            return v.clone()
        raise InputError(f"{name} must be a float, ({D},) per output or ({P},) per parameter; got {tuple(v.shape)}")

    # ------------------------------------------------------------------ helpers
    def _check_input(self, x: TensorLike) -> tuple[torch.Tensor, bool]:
        t = torch.as_tensor(x, dtype=self.dtype, device=self.device)
        if t.dim() == 1 and t.shape[0] == self.in_dim:
            return t.unsqueeze(0), True
        if t.dim() == 2 and t.shape[1] == self.in_dim:
            return t, False
        raise InputError(
            f"{type(self).__name__} input x must have shape (B, {self.in_dim}) or ({self.in_dim},), "
            f"got {tuple(t.shape)}"
        )

    def _check_theta(self, theta: TensorLike, batch: int | None = None) -> torch.Tensor:
        th = torch.as_tensor(theta, dtype=self.dtype, device=self.device)
        P = self.n_params
        ok = (th.dim() == 1 and th.shape[0] == P) or (
            th.dim() == 2 and th.shape[1] == P and (batch is None or th.shape[0] == batch)
        )
        if not ok:
            want = f"({P},)" if batch is None else f"({P},) or ({batch}, {P})"
            raise InputError(f"{type(self).__name__} theta must have shape {want}, got {tuple(th.shape)}")
        return th

    def _unflatten(self, theta: torch.Tensor) -> dict[str, torch.Tensor]:
        """Split a (P,) or (B, P) vector into named tensors (leading B kept)."""
        lead = theta.shape[:-1]
        out, start = {}, 0
        for name, p in self.named_parameters():
            out[name] = theta[..., start : start + p.numel()].reshape(*lead, *p.shape)
            start += p.numel()
        return out
