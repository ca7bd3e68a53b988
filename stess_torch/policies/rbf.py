"""The normalized RBF network policy of the paper (eq. 6).

    y(x; θ) = Σ_i φ_i(x) θ_i,    φ(x) = softmax_i( −‖x − c_i‖² / (2σ_i²) )

which equals Σ_i θ_i ρ_i(x) / Σ_i ρ_i(x) with Gaussian kernels
ρ_i = exp(−‖x − c_i‖²/(2σ²)). The softmax form subtracts the largest exponent
first, so a state far from every kernel gives the nearest kernel's θ instead
of 0/0. θ is (N, D): one row of D outputs per kernel, starting at zero.

Flat parameter layout (what learners see): θ row-major first (index i·D + d),
then the centers (N·d_in) if ``learn_centers``, then log σ (N,) if
``learn_widths`` (log so that any perturbation keeps σ > 0). Every parameter
of kernel i is in exploration group i; the active group at x is the most
active kernel.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from .._constants import derived
from ..errors import InputError
from .base import DEFAULT_DTYPE, Policy, TensorLike


def default_sigma(centers: TensorLike) -> float:
    """The paper's width d_max/√(2N), d_max the largest distance between two centers."""
    c = torch.as_tensor(centers, dtype=DEFAULT_DTYPE)
    n = c.shape[0]
    d_max = float(torch.cdist(c, c).max()) if n > 1 else 0.0
    if d_max <= 0.0:
        raise InputError(
            f"default sigma needs at least two distinct kernel centers (got {n} center(s) with d_max={d_max}); "
            "pass sigma explicitly"
        )
    return d_max / math.sqrt(2 * n)


class RBFPolicy(Policy):
    """Normalized RBF network: ``RBFPolicy(centers (N, d_in), out_dim, sigma=None)``.

    sigma: float or (N,) kernel widths; default ``default_sigma(centers)``.
    learn_centers / learn_widths: make the centers / log-widths trainable
    parameters (then they are part of ``get_flat`` and explored by learners).
    """

    local_exploration = True
    # Parameters or buffers, as learn_centers / learn_widths say (registered in __init__).
    centers: torch.Tensor
    log_sigma: torch.Tensor

    def __init__(
        self,
        centers: TensorLike,
        out_dim: int,
        sigma: TensorLike | None = None,
        learn_centers: bool = False,
        learn_widths: bool = False,
        dtype: torch.dtype = DEFAULT_DTYPE,
    ) -> None:
        c = torch.as_tensor(centers, dtype=dtype)
        if c.dim() != 2 or c.shape[0] < 1 or c.shape[1] < 1:
            raise InputError(f"centers must have shape (N, d_in) with N, d_in >= 1, got {tuple(c.shape)}")
        if not torch.isfinite(c).all():
            raise InputError("centers must be finite")
        n, d_in = c.shape
        super().__init__(d_in, out_dim)
        self.n_kernels = int(n)

        s = torch.as_tensor(default_sigma(c) if sigma is None else sigma, dtype=dtype).reshape(-1)
        if s.numel() == 1:
            s = s.expand(n).clone()
        if s.numel() != n:
            raise InputError(f"sigma must be a float or have shape ({n},), got {tuple(s.shape)}")
        if not (torch.isfinite(s).all() and (s > 0).all()):
            raise InputError(f"sigma must be finite and positive, got {s.tolist()}")

        # Registration order fixes the flat layout: weights, centers, log_sigma.
        self.weights = nn.Parameter(torch.zeros(n, self.out_dim, dtype=dtype))
        if learn_centers:
            self.centers = nn.Parameter(c.clone())
        else:
            self.register_buffer("centers", c.clone())
        if learn_widths:
            self.log_sigma = nn.Parameter(s.log())
        else:
            self.register_buffer("log_sigma", s.log())

    @property
    def sigma(self) -> torch.Tensor:
        """(N,) kernel widths."""
        return self.log_sigma.detach().exp()

    @property
    def theta(self) -> torch.Tensor:
        """(N, D) the kernel weights (a view of the parameter)."""
        return self.weights

    # ---------------------------------------------------------------- kernels
    def _logits(self, x: torch.Tensor, centers: torch.Tensor, log_sigma: torch.Tensor) -> torch.Tensor:
        """−‖x − c‖²/(2σ²): x (B, d); centers (N, d) or (B, N, d); log_sigma (N,) or (B, N)."""
        # Direct differences, not ‖x‖² − 2x·c + ‖c‖²: that expansion cancels badly far away.
        if centers.dim() == 2 and centers.shape[1] <= 4 \
                and not (torch.is_grad_enabled() and (x.requires_grad or centers.requires_grad)):
            # Laid out (B, d, N) and summed over d: for d <= 4 torch sums the last axis of (B, N, d) from
            # left to right too, so the same bits (tests/test_policies.py), without its slow reduction
            # over an inner axis of 2-4 elements (4x faster at B = 10, 5x at B = 1024); from 5 on it uses
            # several accumulators. Not under autograd: the backward would reduce x's gradient over N
            # in another order.
            sq = (x.unsqueeze(-1) - self._centers_t(centers)).pow(2).sum(-2)
        else:
            sq = (x.unsqueeze(-2) - centers).pow(2).sum(-1)
        return -0.5 * sq * self._inv_two_sigma_sq(log_sigma)

    def _centers_t(self, centers: torch.Tensor) -> torch.Tensor:
        """(d, N) contiguous transpose of the (N, d) centers: for the buffer built once (again whenever it
        is replaced or changed in place), for any other tensor at every call."""
        if centers is not self._buffers.get("centers") or centers.is_inference():
            return centers.T.contiguous()
        return derived(self, "_centers_t_cache", (centers,), centers, lambda: centers.T.contiguous())

    def _inv_two_sigma_sq(self, log_sigma: torch.Tensor) -> torch.Tensor:
        """exp(−2 log σ): for the fixed widths (the buffer) computed once, not at every step (the same
        op on the same tensor: the same values), again whenever the buffer is replaced or changed in place."""
        if log_sigma is not self._buffers.get("log_sigma") or log_sigma.requires_grad or log_sigma.is_inference():
            return torch.exp(-2.0 * log_sigma)
        return derived(self, "_inv_cache", (log_sigma,), log_sigma, lambda: torch.exp(-2.0 * log_sigma))

    def activations(self, x: TensorLike) -> torch.Tensor:
        """φ(x): (B, N) normalized kernel activations (rows sum to 1), or (N,)."""
        xb, single = self._check_input(x)
        phi = torch.softmax(self._logits(xb, self.centers, self.log_sigma), dim=-1)
        return phi[0] if single else phi

    def most_active(self, x: TensorLike) -> torch.Tensor:
        """(B,) long index of the kernel with the largest activation (lowest index on ties), or ()."""
        xb, single = self._check_input(x)
        k = torch.argmax(self._logits(xb, self.centers, self.log_sigma), dim=-1)
        return k[0] if single else k

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        phi = torch.softmax(self._logits(x, self.centers, self.log_sigma), dim=-1)
        return phi @ self.weights

    def forward_flat(self, x: TensorLike, theta: TensorLike) -> torch.Tensor:
        """π(x; theta) for theta (P,) or (B, P), batched in closed form."""
        xb, single = self._check_input(x)
        th = self._check_theta(theta, xb.shape[0])
        parts = self._unflatten(th)
        w = parts["weights"]
        c = parts.get("centers", self.centers)
        ls = parts.get("log_sigma", self.log_sigma)
        phi = torch.softmax(self._logits(xb, c, ls), dim=-1)
        y = phi @ w if w.dim() == 2 else torch.bmm(phi.unsqueeze(1), w).squeeze(1)
        return y[0] if single else y

    # ---------------------------------------------------- exploration structure
    @property
    def n_groups(self) -> int:
        return self.n_kernels

    def exploration_groups(self) -> torch.Tensor:
        pieces = []
        for p in self.parameters():
            # Every parameter tensor here has the kernel index as its first axis.
            per_kernel = p.numel() // self.n_kernels
            pieces.append(torch.arange(self.n_kernels, device=p.device).repeat_interleave(per_kernel))
        return torch.cat(pieces)

    def active_group(self, x: TensorLike) -> torch.Tensor:
        return self.most_active(x)

    def explore(self, x: torch.Tensor, base: torch.Tensor, noise: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """``Policy.explore`` with fixed kernels in one pass: the logits give both the most active
        kernel and the activations, and the noise goes onto that kernel's weight row only."""
        if len(self._parameters) > 1:   # learned centers/widths besides the weights: the general path
            return super().explore(x, base, noise)
        W = self.weights
        N = W.shape[0]
        # Called at every control step with tensors that already fit: check shapes only, and
        # fall back to the general checks (conversion, error messages) for anything else.
        fits = isinstance(x, torch.Tensor) and x.dim() == 2 and x.shape[1] == self.in_dim \
            and x.dtype == W.dtype and x.device == W.device
        xb = x if fits else self._check_input(x)[0]
        B = xb.shape[0]
        w = self._weight_rows(base, B, W)
        logits = self._logits(xb, self.centers, self.log_sigma)
        active = torch.argmax(logits, dim=-1)
        if noise is not None:
            if N <= self._EYE_MAX:
                # one_hot(active, N).to(dtype).unsqueeze(-1) as rows of an identity: the same values, one op
                on = self._eye_rows(N, w)[active]
            else:   # the identity would take N² numbers (8,000 kernels: 512 MB)
                on = torch.nn.functional.one_hot(active, N).to(w.dtype).unsqueeze(-1)
            w = w + on * self._weight_rows(noise, B, W)
        y = torch.bmm(torch.softmax(logits, dim=-1).unsqueeze(1), w).squeeze(1)
        return y, active

    _EYE_MAX = 1024   # kernels up to which _eye_rows keeps an (N, N, 1) identity (8 MB in float64)

    def _eye_rows(self, N: int, like: torch.Tensor) -> torch.Tensor:
        """(N, N, 1) identity in like's dtype and device, built once."""
        cached = self.__dict__.get("_eye_cache")
        if cached is None or cached.shape[0] != N or cached.dtype != like.dtype or cached.device != like.device:
            with torch.inference_mode(False), torch.no_grad():
                cached = torch.eye(N, dtype=like.dtype, device=like.device).unsqueeze(-1)
            self.__dict__["_eye_cache"] = cached
        return cached

    def _weight_rows(self, theta: torch.Tensor, B: int, W: torch.Tensor) -> torch.Tensor:
        """theta (B, P) or (P,) as (B, N, D) weight rows (P = N·D: only the weights are parameters).

        A roll-out hands the same base and noise tensors to every step: their (B, N, D) views are
        kept (the last two) and made again only for another tensor, B, or an in-place change.
        """
        cache = self.__dict__.setdefault("_rows_cache", [])
        tracked = isinstance(theta, torch.Tensor) and not theta.is_inference() and not theta.requires_grad
        if tracked:
            for entry in cache:
                if entry[0] is theta and entry[1] == theta._version and entry[2] == B and entry[3] is W:
                    return entry[4]
        if isinstance(theta, torch.Tensor) and theta.dtype == W.dtype and theta.device == W.device \
                and theta.shape in ((B, W.numel()), (W.numel(),)):
            th = theta
        else:
            th = self._check_theta(theta, B)
        rows = th.reshape(-1, *W.shape).expand(B, -1, -1)
        if tracked:
            cache.insert(0, (theta, theta._version, B, W, rows))
            del cache[2:]
        return rows

    def output_index(self) -> torch.Tensor:
        pieces = []
        for name, p in self.named_parameters():
            if name == "weights":
                pieces.append(torch.arange(self.out_dim, device=p.device).repeat(self.n_kernels))
            else:
                pieces.append(torch.full((p.numel(),), -1, dtype=torch.long, device=p.device))
        return torch.cat(pieces)

    def exploration_rates(self, weights: TensorLike, centers: float = 0.0, widths: float = 0.0) -> torch.Tensor:
        """(P,) per-parameter exploration rates for PoWER's ``gamma`` with learned kernels.

        One scalar γ would perturb the centers (metres) and log-widths as much as
        the weights (m/s). ``weights``: a float or (D,) rate per output; ``centers``:
        the rate of each center coordinate in units of (its kernel's σ)², so
        ``centers=0.1`` moves a center by about 0.3 σ; ``widths``: the rate of log σ.
        """
        w = torch.as_tensor(weights, dtype=self.dtype).reshape(-1)
        if w.numel() not in (1, self.out_dim):
            raise InputError(f"weights must be a float or ({self.out_dim},) rates, got shape {tuple(w.shape)}")
        pieces = []
        for name, p in self.named_parameters():
            if name == "weights":
                pieces.append(w.expand(self.out_dim).repeat(self.n_kernels))
            elif name == "centers":
                pieces.append((float(centers) * self.sigma.pow(2)).repeat_interleave(self.in_dim))
            else:
                pieces.append(torch.full((p.numel(),), float(widths), dtype=self.dtype))
        return torch.cat(pieces)

    def __getstate__(self) -> dict:
        # the per-step caches (widths, identity, a roll-out's weight rows) stay behind when pickled
        state = self.__dict__.copy()
        for key in ("_inv_cache", "_eye_cache", "_rows_cache"):
            state.pop(key, None)
        return state

    def extra_repr(self) -> str:
        learned = [n for n, _ in self.named_parameters() if n != "weights"]
        return f"n_kernels={self.n_kernels}, in_dim={self.in_dim}, out_dim={self.out_dim}, learned={learned}"
