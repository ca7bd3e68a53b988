"""Gradients through the cascade: each level's optimality conditions replayed in torch at its active set.

The numeric backends return q̇ as NumPy and know nothing of autograd. When an
input of a level requires grad, ``CascadeSolver`` keeps every level's numeric
answer q̇_p and this module replays the cascade in torch. At level p, with the
active set read off q̇_p:

* V_p: this level's rows that carry a slack: every equality row (its penalty
  ½(a q̇ − l)² is smooth on both sides) and every inequality row outside its
  interval (target t: the bound it violates);
* E_p: rows of the higher levels that sit at a bound of their frozen interval
  [l_i + w_i*, u_i + w_i*] (frozen equality rows always), reduced to a linearly
  independent subset, higher priority first;

level p is then the equality-constrained least-squares problem

    min ½‖A_V q̇ − t_V‖² + ½δ‖q̇‖²   s.t.  A_E q̇ = b_E,

    [δI + A_Vᵀ A_V   A_Eᵀ] [q̇]   [A_Vᵀ t_V]
    [A_E             0   ] [λ] = [b_E     ]

one batched linear solve in torch, t and b functions of the inputs (b through
the higher levels' torch slacks w_i = A_i q̇_i − clip(A_i q̇_i, l_i, u_i), so the
frozen slacks are differentiated too). Where the active set is locally constant
(strict complementarity) this is the exact derivative of eq. 5. The value handed
back is the numeric one (straight-through); the replay's own value agrees with
it to solver tolerance, reported as ``replay_error``.

Degenerate points, documented rather than hidden: a row exactly at its bound
with a zero multiplier (weakly active) is a kink of q̇(inputs); the replay
counts a row active within ``act_tol`` of its bound and so returns one of the
one-sided derivatives. Dependent active rows are dropped: the derivative is the
one along perturbations that keep them consistent (true of duplicated tasks,
which stay duplicates as q moves).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

if TYPE_CHECKING:
    from .backends.base import LevelInfo
    from .level import Level

__all__ = ["ACT_TOL", "replay_cascade"]

ACT_TOL = 1e-7     # a row within ACT_TOL·(1 + |bound|) of its bound is at the bound
RANK_TOL = 1e-9    # a row whose part outside the span of the kept rows is below RANK_TOL·‖row‖ is dependent
_F64 = torch.float64


def _as_torch(x: Any, B: int, tail: tuple[int, ...]) -> torch.Tensor:
    """One Level input (torch with its graph, or NumPy) as a float64 CPU tensor (B, *tail)."""
    t = x.to(device="cpu", dtype=_F64) if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x), dtype=_F64)
    if t.dim() == len(tail):
        t = t.unsqueeze(0)
    return t.expand(B, *tail)


def _level_tensors(lvl: Level, B: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(A (B,m,n), lower (B,m), upper (B,m)) in torch; constants for a level without grad."""
    m, n = lvl.m, lvl.n
    if lvl.torch_inputs is None:
        A = torch.from_numpy(lvl.A_np).expand(B, m, n)
        return A, torch.from_numpy(lvl.lower_np).expand(B, m), torch.from_numpy(lvl.upper_np).expand(B, m)
    A_in, lo_in, up_in = lvl.torch_inputs
    return _as_torch(A_in, B, (m, n)), _as_torch(lo_in, B, (m,)), _as_torch(up_in, B, (m,))


def _independent(G: np.ndarray, active: np.ndarray) -> np.ndarray:
    """(B,F) mask of a maximal independent subset of the active rows of G (B,F,n), in row order.

    Batched Gram–Schmidt (applied twice per row for stability).
    """
    B, F, n = G.shape
    basis = np.zeros((B, n, n))
    count = np.zeros(B, dtype=np.int64)
    keep = np.zeros((B, F), dtype=bool)
    for j in np.flatnonzero(active.any(axis=0)):   # rows inactive everywhere cost nothing
        g = G[:, j, :]
        r = g.copy()
        if count.any():
            for _ in range(2):
                r = r - np.matmul(basis, np.matmul(r[:, None, :], basis)[:, 0, :, None])[:, :, 0]
        norm_r = np.sqrt((r * r).sum(axis=1))
        norm_g = np.sqrt((g * g).sum(axis=1))
        ok = active[:, j] & (norm_r > RANK_TOL * norm_g) & (norm_r > 1e-300) & (count < n)
        if ok.any():
            idx = np.flatnonzero(ok)
            basis[idx, :, count[idx]] = r[idx] / norm_r[idx, None]
            count[idx] += 1
            keep[idx, j] = True
    return keep


def _tol(b: np.ndarray, act_tol: float) -> np.ndarray:
    """Absolute activity tolerance per bound (finite part only: no inf − inf)."""
    return act_tol * (1.0 + np.abs(np.where(np.isfinite(b), b, 0.0)))


def _slack(v: torch.Tensor, lo: torch.Tensor, up: torch.Tensor, above: torch.Tensor, below: torch.Tensor,
           eq: torch.Tensor) -> torch.Tensor:
    """Torch slack of rows with values v at the identified active set (masks are constants)."""
    zero = torch.zeros_like(v)
    return (torch.where(above, v - up, zero) + torch.where(below | eq, v - lo, zero))


def replay_cascade(levels: Sequence[Level], B: int, q_num: np.ndarray, slacks_num: Sequence[np.ndarray],
                   infos: Sequence[LevelInfo], level_qdots: Sequence[np.ndarray], damping: float,
                   act_tol: float = ACT_TOL, straight_through: bool = True
                   ) -> tuple[torch.Tensor, list[torch.Tensor], float]:
    """Replay eq. 5 in torch at the active sets of a numeric solve.

    levels: the ``Level`` list; B the batch size; q_num (B,n) and slacks_num
    [(B,m_p)] the numeric answer, ``infos`` its per-level ``LevelInfo`` and
    ``level_qdots`` [(B,n)] every level's numeric q̇_p. Returns
    (q̇ (B,n), slacks [(B,m_p)], replay_error): float64 CPU tensors whose values
    are the numeric ones and whose gradients are those of the replay;
    replay_error is the largest |q̇_replay − q̇_numeric| over levels and batch.
    ``straight_through=False`` returns the replay's own values instead (smooth in
    the inputs at a fixed active set: what a finite-difference check compares).
    """
    n = levels[0].n
    tensors = [_level_tensors(lvl, B) for lvl in levels]
    q_prev = torch.zeros(B, n, dtype=_F64)
    w_t: list[torch.Tensor] = []
    err = 0.0
    # Stacked frozen data of the levels solved so far (torch and NumPy).
    fA: list[torch.Tensor] = []
    flo: list[torch.Tensor] = []
    fup: list[torch.Tensor] = []
    fw: list[torch.Tensor] = []
    fA_np: list[np.ndarray] = []
    flo_np: list[np.ndarray] = []
    fup_np: list[np.ndarray] = []
    fw_np: list[np.ndarray] = []
    eye = torch.eye(n, dtype=_F64)
    for p, (lvl, (A, lo, up)) in enumerate(zip(levels, tensors, strict=True)):
        qp = level_qdots[p]
        A_np = np.broadcast_to(lvl.A_np, (B, lvl.m, n))
        lo_np = np.broadcast_to(lvl.lower_np, (B, lvl.m))
        up_np = np.broadcast_to(lvl.upper_np, (B, lvl.m))
        v_np = np.einsum("bmn,bn->bm", A_np, qp)
        eq_np = lo_np == up_np
        above_np = ~eq_np & (v_np > up_np + _tol(up_np, act_tol))
        below_np = ~eq_np & (v_np < lo_np - _tol(lo_np, act_tol))
        # A skipped level (numerically met by q̇_{p-1}) still shapes the derivative when it has rows
        # in V (its equality rows): only a level with neither a QP nor V rows is q̇_{p-1} exactly.
        use_kkt = infos[p].solved | (above_np | below_np | eq_np).any(axis=1)
        if use_kkt.any():
            lo0 = torch.where(torch.from_numpy(np.isfinite(lo_np)), lo, torch.zeros_like(lo))
            up0 = torch.where(torch.from_numpy(np.isfinite(up_np)), up, torch.zeros_like(up))
            above, below, eq = (torch.from_numpy(np.ascontiguousarray(a)) for a in (above_np, below_np, eq_np))
            s = (above | below | eq).to(_F64)
            target = torch.where(above, up0, lo0) * s
            H = damping * eye + A.transpose(1, 2) @ (s.unsqueeze(-1) * A)
            rhs = (A.transpose(1, 2) @ (s * target).unsqueeze(-1))[..., 0]
            if fA:
                Af, lof, upf, wf = (torch.cat(x, 1) for x in (fA, flo, fup, fw))
                Af_np, lof_np, upf_np, wf_np = (np.concatenate(x, 1) for x in (fA_np, flo_np, fup_np, fw_np))
                vf = np.einsum("bfn,bn->bf", Af_np, qp)
                FL, FU = lof_np + wf_np, upf_np + wf_np
                feq = lof_np == upf_np
                at_up = ~feq & np.isfinite(FU) & (vf >= FU - _tol(FU, act_tol))
                at_lo = ~feq & np.isfinite(FL) & (vf <= FL + _tol(FL, act_tol)) & ~at_up
                keep = _independent(Af_np, feq | at_up | at_lo)
                k = torch.from_numpy(keep).to(_F64)
                up_side = torch.from_numpy(at_up & keep)
                lo_side = torch.from_numpy((feq | at_lo) & keep)
                zero = torch.zeros_like(wf)
                b = torch.where(up_side, upf.masked_fill(~torch.from_numpy(np.isfinite(upf_np)), 0.0) + wf, zero) \
                    + torch.where(lo_side, lof.masked_fill(~torch.from_numpy(np.isfinite(lof_np)), 0.0) + wf, zero)
                G = k.unsqueeze(-1) * Af
                top = torch.cat([H, G.transpose(1, 2)], 2)
                bot = torch.cat([G, torch.diag_embed(1.0 - k)], 2)
                K = torch.cat([top, bot], 1)
                sol = torch.linalg.solve(K, torch.cat([rhs, b], 1).unsqueeze(-1))[..., 0][:, :n]
            else:
                sol = torch.linalg.solve(H, rhs.unsqueeze(-1))[..., 0]
            q_p = torch.where(torch.from_numpy(use_kkt).unsqueeze(1), sol, q_prev)
        else:
            # Skipped everywhere with nothing in V: q̇_p = q̇_{p-1} exactly (backends/base.py, "Skip").
            q_p = q_prev
            above = torch.from_numpy(np.ascontiguousarray(above_np))
            below = torch.from_numpy(np.ascontiguousarray(below_np))
            eq = torch.from_numpy(np.ascontiguousarray(eq_np))
        err = max(err, float(np.abs(q_p.detach().numpy() - qp).max()) if q_p.numel() else 0.0)
        v = (A @ q_p.unsqueeze(-1))[..., 0]
        w = _slack(v, lo, up, above, below, eq)
        w_t.append(w)
        fA.append(A)
        flo.append(lo)
        fup.append(up)
        fw.append(w)
        fA_np.append(A_np)
        flo_np.append(lo_np)
        fup_np.append(up_np)
        fw_np.append(slacks_num[p])
        q_prev = q_p
    if not straight_through:
        return q_prev, w_t, err
    # Straight-through: the numeric values bit for bit (x − x.detach() is exactly 0), the replay's gradients.
    q_out = torch.from_numpy(q_num) + (q_prev - q_prev.detach())
    w_out = [torch.from_numpy(np.ascontiguousarray(wn)) + (w - w.detach())
             for w, wn in zip(w_t, slacks_num, strict=True)]
    return q_out, w_out, err
