"""A reduced level (see base.py) as the data of a dense ProxQP problem, in x = (z, w_I):

    min ½ xᵀ diag(damping·I + M_EᵀM_E, I) x + (c - M_Eᵀ b_E, 0)ᵀ x
    s.t. [F_lo; M_lo_I] <= [[F, 0], [M_I, -I]] x <= [F_hi; M_hi_I]

Equality rows of the level are folded into the cost (w_E = M_E z - b_E exactly),
so only inequality rows carry a slack variable; all constraints are box rows
l <= Cx <= u (no equality block: the frozen equalities were eliminated).
"""

from __future__ import annotations

import numpy as np

from .base import ReducedLevel

__all__ = ["LevelPacking", "Packed"]

# (H or None: the QP keeps its own, g, C, l, u), stacked over the packed elements
Packed = tuple[np.ndarray | None, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
# a packing's buffers: (H0 the constant part of H, H, g, C)
_Buffers = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class LevelPacking:
    """Packs reduced levels into ProxQP's (H, g, C, l, u); the constant blocks in buffers kept per
    (level, batch, sizes), reused by every later level of that shape until :meth:`clear`."""

    def __init__(self, damping: float) -> None:
        self.damping = damping
        self._buffers: dict[tuple[int, int, int, int, int], _Buffers] = {}   # per (level, k, r, f, mi)
        self._diagonals: dict[tuple[int, int], np.ndarray] = {}   # full_H's constant H per (r, nv)

    def clear(self) -> None:
        self._buffers.clear()
        self._diagonals.clear()

    def pack(self, prob: ReducedLevel, sel: np.ndarray | None, eq: np.ndarray, ineq: np.ndarray) -> Packed:
        """Stacked (H, g, C, l, u) for the elements ``sel`` (None: all) sharing one
        row pattern (``eq``/``ineq`` flags of this level's rows).

        H is None when it does not depend on the data (no equality rows): the QP
        keeps its own. Constant blocks live in cached buffers; without slack rows
        C, l, u are views of the frozen rows as given."""
        r, f = prob.r, prob.f
        m = prob.C.shape[1] - f
        ne, mi = int(np.count_nonzero(eq)), int(np.count_nonzero(ineq))
        Cs = prob.C if sel is None else prob.C[sel]
        los = prob.lo if sel is None else prob.lo[sel]
        his = prob.hi if sel is None else prob.hi[sel]
        c = prob.c if sel is None else prob.c[sel]
        k = Cs.shape[0]
        nv = r + mi
        key = (prob.level, k, r, f, mi)
        buf = self._buffers.get(key)
        if buf is None:
            d = np.concatenate([np.full(r, self.damping), np.ones(mi)])
            H0 = np.zeros((k, nv, nv))
            H0[:, np.arange(nv), np.arange(nv)] = d
            C0 = np.zeros((k, f + mi, nv))
            C0[:, np.arange(f, f + mi), np.arange(r, nv)] = -1.0
            buf = self._buffers[key] = (H0, H0.copy(), np.zeros((k, nv)), C0)
        H0, Hb, g, C = buf
        if ne == 0:
            g[:, :r] = c
        else:
            Me = Cs[:, f:] if ne == m else Cs[:, f:][:, eq]
            be = los[:, f:] if ne == m else los[:, f:][:, eq]
            MeT = Me.transpose(0, 2, 1)
            np.matmul(MeT, Me, out=Hb[:, :r, :r])
            Hb[:, :r, :r] += H0[:, :r, :r]
            np.subtract(c, np.matmul(MeT, be[:, :, None])[:, :, 0], out=g[:, :r])
        H = Hb if ne else None
        if mi == 0:
            return H, g, Cs[:, :f], los[:, :f], his[:, :f]
        C[:, :, :r] = Cs if mi == m else np.concatenate([Cs[:, :f], Cs[:, f:][:, ineq]], axis=1)
        if mi == m:
            return H, g, C, los, his
        keep = np.concatenate([np.ones(f, bool), ineq])
        return H, g, C, los[:, keep], his[:, keep]

    def full_H(self, H: np.ndarray | None, r: int, nv: int) -> np.ndarray:
        """H for init(): the constant diag(damping·I, I) when the pack left it out (cached: read only)."""
        if H is not None:
            return H
        D = self._diagonals.get((r, nv))
        if D is None:
            D = self._diagonals[(r, nv)] = np.diag(np.concatenate([np.full(r, self.damping), np.ones(nv - r)]))
        return D
