"""Level: the rows of one priority level, ``lower <= A q̇ - w <= upper``.

A Level validates its data once and keeps a float64 NumPy copy, because every
backend hands NumPy arrays to a C++ solver; the torch device and dtype of the
input are remembered so that the cascade returns tensors where they came from.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import torch

from ..errors import InputError

__all__ = ["Level"]

#: A level's A, lower or upper: a torch tensor or anything NumPy reads as numbers.
LevelData = torch.Tensor | npt.ArrayLike


def _to_numpy(x: LevelData, what: str, name: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        if x.requires_grad:   # .numpy() refuses a tensor that requires grad; detach is a no-op otherwise
            x = x.detach()
        if x.device.type != "cpu":
            x = x.cpu()
        x = x.numpy()
    if type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous:
        return x
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: argument '{what}' is not numeric ({type(x).__name__})") from exc
    # Solvers read the buffers directly: contiguous float64 avoids a copy per call.
    return np.ascontiguousarray(arr)


_all = np.logical_and.reduce   # ndarray.all without its Python wrapper
_MAX = float(np.finfo(np.float64).max)


def _first_index(mask: np.ndarray) -> tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(mask)[0])


class Level:
    """One priority level of the cascade.

    ``A`` is (B,m,n) or (m,n); ``lower`` and ``upper`` are (B,m) or (m,), torch
    tensors or array-likes. ±inf bounds are allowed (a row with both infinite is
    inactive); ``lower == upper`` makes an equality row. Bounds given unbatched
    with a batched ``A`` are shared by every batch element. An unbatched ``A``
    with batched bounds is an error (the rows would be ambiguous).

    Raises ``ValueError`` naming the argument, the level ``name``, the expected
    and actual shapes, or the (batch, row) position of a bad value.
    """

    __slots__ = ("A_np", "lower_np", "upper_np", "batched", "name", "device", "dtype", "torch_inputs")

    def __init__(self, A: LevelData, lower: LevelData, upper: LevelData, name: str | None = None) -> None:
        self.name = name
        label = f"Level {name!r}" if name is not None else "Level"
        T = torch.Tensor
        # A level of the hierarchy's step (three tensors) is told apart without generator expressions.
        # Inputs that carry an autograd graph are kept as given: the cascade then
        # replays its solution in torch to differentiate it (hierarchy/differentiable.py).
        ref: torch.Tensor | None
        if isinstance(A, T) and isinstance(lower, T) and isinstance(upper, T):
            ref = A
            grad = (A.requires_grad or lower.requires_grad or upper.requires_grad) and torch.is_grad_enabled()
        else:
            ref = next((x for x in (A, lower, upper) if isinstance(x, T)), None)
            grad = torch.is_grad_enabled() and any(isinstance(x, T) and x.requires_grad for x in (A, lower, upper))
        self.device = ref.device if ref is not None else torch.device("cpu")
        self.dtype = ref.dtype if ref is not None and ref.is_floating_point() else torch.float64
        self.torch_inputs: tuple[LevelData, LevelData, LevelData] | None = (A, lower, upper) if grad else None

        A_np = _to_numpy(A, "A", label)
        lo = _to_numpy(lower, "lower", label)
        up = _to_numpy(upper, "upper", label)
        if A_np.ndim not in (2, 3):
            raise InputError(f"{label}: argument 'A' must be (B,m,n) or (m,n), got shape {tuple(A_np.shape)}")
        self.batched = A_np.ndim == 3
        if not self.batched:
            A_np = A_np[None]
        B, m, n = A_np.shape
        if n == 0:
            raise InputError(f"{label}: argument 'A' has no columns (n=0), shape {tuple(A_np.shape)}")
        for what, arr in (("lower", lo), ("upper", up)):
            if arr.shape == (m,) or (self.batched and arr.shape == (B, m)):
                continue
            expected = f"({B}, {m}) or ({m},)" if self.batched else f"({m},)"
            raise InputError(
                f"{label}: argument '{what}' has shape {tuple(arr.shape)}, expected {expected} "
                f"to match A of shape {tuple(A_np.shape if self.batched else A_np.shape[1:])}")
        if lo.ndim == 1:   # shared by every batch element
            lo = lo[None] if B == 1 else np.broadcast_to(lo, (B, m))
        if up.ndim == 1:
            up = up[None] if B == 1 else np.broadcast_to(up, (B, m))
        # Few numpy calls for the common case; the detailed diagnosis only on failure. A's sum is
        # finite when every entry is (an overflowing sum only costs the diagnosis, which then passes).
        # With lower raised to -MAX and upper cut to MAX, lower <= upper fails for NaN, lower > upper,
        # lower = +inf and upper = -inf: every bad bound.
        if not (math.isfinite(np.add.reduce(A_np, axis=None))
                and _all(np.maximum(lo, -_MAX) <= np.minimum(up, _MAX), None)):
            self._diagnose(label, A_np, lo, up)
        self.A_np = A_np
        self.lower_np = lo if lo.flags.c_contiguous else np.ascontiguousarray(lo)
        self.upper_np = up if up.flags.c_contiguous else np.ascontiguousarray(up)

    @staticmethod
    def _diagnose(label: str, A_np: np.ndarray, lo: np.ndarray, up: np.ndarray) -> None:
        if not np.isfinite(A_np).all():
            b, i, j = _first_index(~np.isfinite(A_np))
            raise InputError(f"{label}: argument 'A' has a non-finite entry {A_np[b, i, j]} at "
                             f"batch {b}, row {i}, column {j}")
        for what, arr in (("lower", lo), ("upper", up)):
            if np.isnan(arr).any():
                b, i = _first_index(np.isnan(arr))
                raise InputError(f"{label}: argument '{what}' is NaN at batch {b}, row {i}")
        if (lo > up).any():
            b, i = _first_index(lo > up)
            raise InputError(f"{label}: lower > upper at row {i}, batch {b}: "
                             f"lower={float(lo[b, i])}, upper={float(up[b, i])}")
        # lower=+inf or upper=-inf can only be met with an infinite slack.
        bad = (lo == np.inf) | (up == -np.inf)
        if not bad.any():
            return   # a false alarm of the fast check (A's sum overflowed): the level is fine
        b, i = _first_index(bad)
        raise InputError(f"{label}: row {i}, batch {b} has an unsatisfiable bound "
                         f"(lower={float(lo[b, i])}, upper={float(up[b, i])})")

    @property
    def requires_grad(self) -> bool:
        """True when A, lower or upper is a tensor that requires grad (autograd flows through the cascade)."""
        return self.torch_inputs is not None

    @property
    def batch_size(self) -> int:
        return self.A_np.shape[0]

    @property
    def m(self) -> int:
        """Number of rows."""
        return self.A_np.shape[1]

    @property
    def n(self) -> int:
        """Number of columns (joints)."""
        return self.A_np.shape[2]

    def _tensor(self, arr: np.ndarray) -> torch.Tensor:
        t = torch.from_numpy(arr if self.batched else arr[0])
        return t.to(device=self.device, dtype=self.dtype)

    @property
    def A(self) -> torch.Tensor:
        return self._tensor(self.A_np)

    @property
    def lower(self) -> torch.Tensor:
        return self._tensor(self.lower_np)

    @property
    def upper(self) -> torch.Tensor:
        return self._tensor(self.upper_np)

    def __repr__(self) -> str:
        shape = (self.batch_size, self.m, self.n) if self.batched else (self.m, self.n)
        tag = f"{self.name!r}, " if self.name is not None else ""
        return f"Level({tag}A{shape})"
