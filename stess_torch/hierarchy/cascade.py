"""The strict task-priority cascade (paper section II-A, eq. 5): public entry points.

``CascadeSolver`` owns a backend and its QP objects, so repeated calls (control
steps) warm-start from the previous step; ``solve_cascade`` is the one-shot form.
The math and its reformulations live in ``backends/base.py``. When a level's
A, lower or upper requires grad, the answer carries gradients (exact at a locally
constant active set, ``differentiable.py``); otherwise no autograd work is done.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from ..errors import InputError
from .backends import make_backend
from .backends.base import CascadeBackend, LevelInfo, SolverError
from .level import Level

__all__ = ["CascadeSolution", "CascadeSolver", "SolverError", "LevelInfo", "solve_cascade"]

#: What a cascade takes for a level: a ``Level`` or its (A, lower, upper).
LevelLike = Level | Sequence[Any]


@dataclass
class CascadeSolution:
    """``qdot`` (B,n) and one slack tensor (B,m_p) per level; unbatched input gives
    (n,) and (m_p,). ``info[p]`` says, per batch element, whether level p was
    solved (``solved``; False means the previous answer already met the level) and
    how many QP iterations it took (0 where a checked active-set guess answered it)."""

    qdot: torch.Tensor
    slacks: list[torch.Tensor]
    info: list[LevelInfo] = field(default_factory=list)
    #: With inputs that require grad: largest |q̇| difference between the torch
    #: replay that carries the gradients and the numeric answer (None otherwise).
    replay_error: float | None = None


def _as_level(lvl: LevelLike, index: int) -> Level:
    if isinstance(lvl, Level):
        return lvl
    if isinstance(lvl, (tuple, list)) and len(lvl) == 3:
        A, lower, upper = lvl
        return Level(A, lower, upper, name=str(index))
    raise InputError(f"level {index}: expected a Level or an (A, lower, upper) tuple, got {type(lvl).__name__}")


class CascadeSolver:
    """Reusable cascade solver.

    ``backend``: "proxsuite" (default), "daqp" or "naive" (qpsolvers/proxqp rebuilt
    every call, the baseline). ``damping`` > 0 is eq. 5's ½·damping·‖q̇‖².
    ``skip_satisfied`` (default True; False for "naive") skips levels the
    previous answer already meets (exact, see backends/base.py). Other keywords go to the backend
    (e.g. ``eps_abs``/``max_iter``/``num_threads`` for proxsuite, ``iter_limit``
    for daqp). QP objects are kept between calls while the sizes (B, n, m_p)
    stay the same and are rebuilt when they change. ``one_call`` ("auto", True, False): whether a
    roll-out's step runs as one C++ call (hierarchy/compiled_step.py).
    """

    def __init__(self, backend: str = "proxsuite", damping: float = 1e-4, one_call: str | bool = "auto",
                 **options: Any) -> None:
        if not (isinstance(one_call, bool) or one_call == "auto"):
            raise InputError(f"solver.one_call must be auto, true or false, got {one_call!r}")
        # Whether a roll-out's control step runs as one C++ call (hierarchy/compiled_step.py): "auto"
        # where the stack allows it and the compiled cascade, chain and rows are all selected.
        self.one_call = one_call
        self.backend_name = backend
        self._backend: CascadeBackend = make_backend(backend, damping=damping, **options)
        self._sizes: tuple[int, int, tuple[int, ...]] | None = None

    @property
    def damping(self) -> float:
        return self._backend.damping

    @property
    def backend(self) -> CascadeBackend:
        return self._backend

    def reset(self) -> None:
        """Drop the cached QP objects; the next solve starts cold."""
        self._backend.reset()
        self._sizes = None

    def forget(self, elems: Sequence[int]) -> None:
        """Cold starts for batch elements ``elems`` only (the others keep their warm starts)."""
        self._backend.forget(elems)

    def solve(self, levels: Iterable[LevelLike]) -> CascadeSolution:
        """Solve the cascade for ``levels`` (highest priority first)."""
        levels = [lvl if isinstance(lvl, Level) else _as_level(lvl, i) for i, lvl in enumerate(levels)]
        if not levels:
            raise InputError("solve: need at least one level")
        ref = levels[0]
        n = ref.n
        B, batched = 1, False
        for i, lvl in enumerate(levels):
            if lvl.n != n:
                raise InputError(f"level {i}: argument 'A' has n={lvl.n} columns, expected n={n} like level 0")
            if lvl.batched:
                if not batched:
                    B, batched, first = lvl.batch_size, True, i
                elif lvl.batch_size != B:
                    raise InputError(f"level {i}: batch size {lvl.batch_size}, expected B={B} like level {first}")
        As, los, ups = [], [], []
        for lvl in levels:
            if lvl.A_np.shape[0] == B:
                As.append(lvl.A_np)
                los.append(lvl.lower_np)
                ups.append(lvl.upper_np)
            else:  # an unbatched level shared by every batch element
                As.append(np.broadcast_to(lvl.A_np, (B,) + lvl.A_np.shape[1:]))
                los.append(np.broadcast_to(lvl.lower_np, (B, lvl.m)))
                ups.append(np.broadcast_to(lvl.upper_np, (B, lvl.m)))
        sizes = (B, n, tuple(A.shape[1] for A in As))
        if sizes != self._sizes:
            self._backend.reset()
            self._sizes = sizes
        grad = any(lvl.torch_inputs is not None for lvl in levels)
        self._backend.record_levels = grad
        q, slacks, info = self._backend.solve(As, los, ups)
        plain = ref.device.type == "cpu" and ref.dtype == torch.float64
        if grad:
            # Autograd through eq. 5: replay each level at its active set (differentiable.py).
            from .differentiable import replay_cascade
            qt, wt, err = replay_cascade(levels, B, q, slacks, info, self._backend.level_qdots, self.damping)

            def tout(t: torch.Tensor) -> torch.Tensor:
                t = t if batched else t[0]
                return t if plain else t.to(device=ref.device, dtype=ref.dtype)

            return CascadeSolution(tout(qt), [tout(w) for w in wt], info, replay_error=err)

        def out(a: np.ndarray) -> torch.Tensor:
            t = torch.from_numpy(a if batched else a[0])
            return t if plain else t.to(device=ref.device, dtype=ref.dtype)

        return CascadeSolution(out(q), [out(w) for w in slacks], info)

    __call__ = solve


def solve_cascade(levels: Iterable[LevelLike], damping: float | None = None, solver: str | CascadeSolver = "proxsuite",
                  **options: Any) -> CascadeSolution:
    """Solve eq. 5 once: ``qdot`` is the last level's answer, ``slacks[p]`` level p's w_p.

    ``solver`` is a backend name ("proxsuite", "daqp", "naive") or a
    ``CascadeSolver`` (then it is reused, with its warm starts and its damping).
    ``damping`` defaults to 1e-4.
    """
    if isinstance(solver, CascadeSolver):
        if damping is not None and float(damping) != solver.damping:
            raise InputError(f"solve_cascade: damping={damping} differs from the given "
                             f"CascadeSolver's damping={solver.damping}")
        if options:
            raise InputError(f"solve_cascade: options {sorted(options)} cannot be applied to an existing CascadeSolver")
        return solver.solve(levels)
    return CascadeSolver(solver, damping=1e-4 if damping is None else damping, **options).solve(levels)
