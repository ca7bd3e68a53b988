"""The cascade loop shared by every backend, and the reduced QP it hands them.

Level p of eq. 5 solves, in (q̇, w_p),

    min ½‖w_p‖² + ½·damping·‖q̇‖²
    s.t. lower_i + w_i* <= A_i q̇ <= upper_i + w_i*   (i < p, frozen)
         lower_p <= A_p q̇ - w_p <= upper_p

Three reformulations, exact up to solver tolerance, are applied before a
backend sees a level (q̇_prev is the previous level's answer):

* Skip: q̇_prev has the smallest ‖q̇‖ on the frozen set (it solved level p-1
  with the same damping), so when it already meets level p's rows it *is*
  level p's unique optimum, with w_p = 0. No QP is built.
* Pinned rows: an equality row (lower == upper) stays an equality once frozen.
  Stacked over levels such rows are often rank deficient (the same 3 reach rows
  on two levels; more rows than joints), and their frozen right-hand sides
  b_i + w_i* agree only to solver tolerance. Instead of handing a solver that
  inconsistent, rank-deficient equality block, we keep their values at
  A q̇_prev (consistent by construction) and move in their null space,
  q̇ = q̇_prev + N z, N orthonormal from an SVD that decides the rank: dependent
  rows cost nothing, the QP shrinks, a fully pinned level needs no QP.
* Guessed active sets: a level whose own rows are all equalities is solved
  without a QP when a guessed set of binding frozen rows passes the KKT checks:
  none binding (one r×r solve), or those that bound in the element's previous
  answer at this level (active_set.py). Exact (the optimum is unique); only the
  elements whose guesses fail go to the QP solver.
* Widening: the other frozen intervals [lower_i + w_i*, upper_i + w_i*] are
  stretched to contain A_i q̇_prev, which meets them only to the previous
  solve's tolerance. Then z = 0 is feasible in floating point: a level can never
  be infeasible, and an "infeasible" verdict (which ProxQP's default detection
  gives on degenerate frozen vertices) is always a solver error.

The slack of a level is recomputed from its answer, w = A q̇ - clip(A q̇, l, u),
which is its exact value for that q̇ (and 0, not 1e-12, on met rows).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from ...errors import InputError, SolverError
from .active_set import (
    active_set_optimum,
    equality_cost,
    rows_at_bounds,
    unconstrained_optimum,
)

__all__ = ["SolverError", "LevelInfo", "ReducedLevel", "CascadeBackend"]


class LevelInfo(NamedTuple):
    """What happened at one level, per batch element."""

    solved: np.ndarray       # (B,) bool: the level was solved (False: skipped, q̇_prev was optimal)
    iterations: np.ndarray   # (B,) int: QP solver iterations (0 when skipped or answered by a checked guess)


class ReducedLevel:
    """Level p for the k batch elements ``elems`` that need a QP, in z (dim r).

        min  ½·damping·‖z‖² + cᵀz + ½‖w‖²
        s.t. lo[:, :f] <= C[:, :f] z <= hi[:, :f]             (frozen rows; ±inf: inactive)
             lo[:, f:] <= C[:, f:] z - w <= hi[:, f:]         (this level's rows)

    and q̇ = q̇_prev + N z. ``lo == hi`` in the level part marks an equality row;
    z = 0 is feasible. The arrays may be views of the caller's buffers: read only.
    ``c`` (k, r); ``C`` (k, f+m, r): frozen rows, then this level's rows; ``lo``,
    ``hi`` (k, f+m); ``f`` the number of frozen rows; ``eq`` and ``active``
    (k, m) flag this level's equality rows and rows with a finite bound.
    """

    __slots__ = ("level", "elems", "damping", "c", "C", "lo", "hi", "f", "eq", "active")

    def __init__(self, level: int, elems: np.ndarray, damping: float, c: np.ndarray, C: np.ndarray,
                 lo: np.ndarray, hi: np.ndarray, f: int, eq: np.ndarray, active: np.ndarray) -> None:
        self.level, self.elems, self.damping, self.c = level, elems, damping, c
        self.C, self.lo, self.hi, self.f = C, lo, hi, f
        self.eq, self.active = eq, active

    @property
    def r(self) -> int:
        return self.C.shape[2]

    @property
    def F(self) -> np.ndarray:
        return self.C[:, :self.f]

    @property
    def M(self) -> np.ndarray:
        return self.C[:, self.f:]

    @property
    def F_lo(self) -> np.ndarray:
        return self.lo[:, :self.f]

    @property
    def F_hi(self) -> np.ndarray:
        return self.hi[:, :self.f]

    @property
    def M_lo(self) -> np.ndarray:
        return self.lo[:, self.f:]

    @property
    def M_hi(self) -> np.ndarray:
        return self.hi[:, self.f:]


def _bmv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product (k,m,n) x (k,n) -> (k,m)."""
    return np.matmul(A, x[:, :, None])[:, :, 0]


_any_rows = np.logical_or.reduce   # (k, m) -> (k,) with axis=1; cheaper than ndarray.any


def _clip(v: np.ndarray | float, lo: np.ndarray, up: np.ndarray) -> np.ndarray:
    # Two ufuncs: about half the cost of np.clip's Python wrapper on small arrays.
    return np.minimum(np.maximum(v, lo), up)


class CascadeBackend:
    """Runs eq. 5 level by level; subclasses solve one ``ReducedLevel``.

    ``skip_satisfied`` turns the exact skip rule on (default);
    ``guess_active_set`` the checked active-set guesses for equality levels
    (for levels of at least ``guess_min_batch`` elements); ``rank_tol`` is the
    relative singular-value threshold of the pinned-row null space.
    """

    name = "base"
    kkt_tol = 1e-11     # KKT residual a guessed active set must meet: ProxQP's eps_abs here
    active_tol = 1e-9   # |F z - bound| of a row taken as binding for the next guess
    # The guesses cost ~70 µs of numpy per level call and save a QP per element: below this
    # many elements they do not pay (bench.py, B=1: ProxSuite 90 µs a step without, 159 µs with).
    guess_min_batch = 4

    def __init__(self, damping: float = 1e-4, skip_satisfied: bool = True, rank_tol: float = 1e-10,
                 guess_active_set: bool = True) -> None:
        damping = float(damping)
        if not np.isfinite(damping) or damping <= 0:
            raise InputError(f"damping must be a finite number > 0 (strictly convex levels), got {damping}")
        self.damping = damping
        self.skip_satisfied = bool(skip_satisfied)
        self.guess_active_set = bool(guess_active_set)
        # level -> (B,f) masks of the frozen rows at lo / at hi in the last answer (the next guess)
        self._binding: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.solves = 0   # calls of solve(): tells a backend whether its cached answer is from the last one
        self.rank_tol = float(rank_tol)
        # When True, solve() keeps every level's answer in ``level_qdots`` (the
        # differentiable replay needs each level's active set, hierarchy/differentiable.py).
        self.record_levels = False
        self.level_qdots: list[np.ndarray] = []

    def reset(self) -> None:
        """Forget cached solver objects and active-set guesses (the next solve starts cold).
        Subclasses that keep more extend this."""
        self._binding.clear()

    def forget(self, elems: Sequence[int]) -> None:
        """Forget what batch elements ``elems`` carry from earlier solves (their next solve starts
        cold, as after ``reset``), keeping the others' warm starts: one arm of a vector env resets.
        Subclasses that keep more per element extend this."""
        idx = np.asarray(elems, dtype=np.int64)
        for at_lo, at_hi in self._binding.values():
            at_lo[idx] = False
            at_hi[idx] = False

    # -- subclass hook -------------------------------------------------------
    def solve_reduced(self, prob: ReducedLevel, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        """Return (z (k,r), iterations (k,)); raise SolverError on any unsolved element."""
        raise NotImplementedError

    # -- the cascade ---------------------------------------------------------
    def solve(self, As: Sequence[np.ndarray], los: Sequence[np.ndarray], ups: Sequence[np.ndarray]
              ) -> tuple[np.ndarray, list[np.ndarray], list[LevelInfo]]:
        """As[p] (B,m_p,n), los[p]/ups[p] (B,m_p) float64 -> (q̇ (B,n), slacks, infos)."""
        self.solves += 1
        P = len(As)
        B, _, n = As[0].shape
        offs = [0]
        for A in As:
            offs.append(offs[-1] + A.shape[1])
        # All rows stacked once: level p's frozen rows are then rows [0, offs[p]).
        C = As[0] if P == 1 else np.concatenate(As, axis=1)
        LO = los[0] if P == 1 else np.concatenate(los, axis=1)
        UP = ups[0] if P == 1 else np.concatenate(ups, axis=1)
        # Frozen intervals lower + w*, upper + w*; a level that needs no QP has
        # w* = 0, so they start as the bounds and only solved levels rewrite theirs.
        FLO = LO.copy()
        FHI = UP.copy()
        EQ = LO == UP
        ACT = (LO > -np.inf) | (UP < np.inf)
        # While q̇ is still 0 (no level solved yet) every slack is -clip(0, l, u).
        W0 = -_clip(0.0, LO, UP)
        q = np.zeros((B, n))
        moved = False
        no_iters = np.zeros(B, dtype=np.int64)   # shared by the levels that need no QP
        slacks, infos = [], []
        record = self.record_levels
        self.level_qdots = []
        for p in range(P):
            o, o2 = offs[p], offs[p + 1]
            A, lo, up = C[:, o:o2], LO[:, o:o2], UP[:, o:o2]
            if moved:
                v = _bmv(A, q)
                w = v - _clip(v, lo, up)
            else:
                w = W0[:, o:o2]
            need = _any_rows(w if self.skip_satisfied else ACT[:, o:o2], 1)
            elems = need.nonzero()[0]
            k = len(elems)
            if k == 0:
                slacks.append(w)
                infos.append(LevelInfo(need, no_iters))
                if record:
                    self.level_qdots.append(q.copy())
                continue
            iters = np.zeros(B, dtype=np.int64)
            if k == B:
                sel = slice(None)
                Ck, qk = C[:, :o2], q
            else:
                sel = elems
                Ck, qk = C[sel, :o2], q[sel]
            # z = q̇ - q̇_prev: bounds shifted by the current row values; frozen ones
            # stretched to contain them (min(., 0) / max(., 0)), see the module doc.
            if moved:
                vk = _bmv(Ck, qk)
                Lk = FLO[sel, :o2] - vk
                Hk = FHI[sel, :o2] - vk
            else:
                Lk = FLO[sel, :o2].copy()
                Hk = FHI[sel, :o2].copy()
            if o:
                np.minimum(Lk[:, :o], 0.0, out=Lk[:, :o])
                np.maximum(Hk[:, :o], 0.0, out=Hk[:, :o])
                pinned = EQ[sel, :o]
            eq, act = EQ[sel, o:o2], ACT[sel, o:o2]
            if not o or not np.count_nonzero(pinned):
                prob = ReducedLevel(p, elems, self.damping, self.damping * qk, Ck, Lk, Hk, o, eq, act)
                z, it = self._solve_level(prob, B)
                q[sel] = qk + z
            else:
                q[sel], it = self._solve_pinned(p, elems, B, qk, Ck, Lk, Hk, o, pinned, eq, act)
            moved = True
            iters[sel] = it
            v = _bmv(A, q)
            w = v - _clip(v, lo, up)
            slacks.append(w)
            infos.append(LevelInfo(need, iters))
            if record:
                self.level_qdots.append(q.copy())
            if p + 1 < P:
                np.add(lo, w, out=FLO[:, o:o2])
                np.add(up, w, out=FHI[:, o:o2])
        return q, slacks, infos

    def _solve_level(self, prob: ReducedLevel, B: int) -> tuple[np.ndarray, np.ndarray]:
        """z (k,r) and iterations (k,) for ``prob``: a checked guess where one holds, else the backend's QP."""
        if self.guess_active_set and len(prob.elems) >= self.guess_min_batch:
            z, iters = self._solve_guessed(prob, B)
        else:
            z, iters = self.solve_reduced(prob, B)
        self._check_finite(z, prob)
        return z, iters

    def _solve_guessed(self, prob: ReducedLevel, B: int) -> tuple[np.ndarray, np.ndarray]:
        """The active-set guesses of active_set.py for the elements of an equality level; the rest by QP."""
        f, k, elems = prob.f, len(prob.elems), prob.elems
        # Only elements without one- or two-sided rows of their own at this level.
        cand = np.flatnonzero(~_any_rows(prob.active & ~prob.eq, 1))
        if not len(cand):
            return self.solve_reduced(prob, B)
        z = np.empty((k, prob.r))
        iters = np.zeros(k, dtype=np.int64)
        done = np.zeros(k, dtype=bool)
        C, lo, hi = prob.C[cand], prob.lo[cand], prob.hi[cand]
        F, Flo, Fhi = C[:, :f], lo[:, :f], hi[:, :f]
        H, g = equality_cost(prob.damping, prob.c[cand], C[:, f:], lo[:, f:], prob.eq[cand])
        zc, ok = unconstrained_optimum(H, g, F, Flo, Fhi)
        z[cand[ok]] = zc[ok]
        done[cand[ok]] = True
        memo = self._binding.get(prob.level)
        if memo is None or memo[0].shape != (B, f):
            memo = self._binding[prob.level] = (np.zeros((B, f), bool), np.zeros((B, f), bool))
        # Second guess, for the others: the rows that bound in the element's previous answer.
        at_lo, at_hi = memo[0][elems[cand]], memo[1][elems[cand]]
        j = np.flatnonzero(~ok & _any_rows(at_lo | at_hi, 1))
        if len(j):
            zj, okj = active_set_optimum(H[j], g[j], F[j], Flo[j], Fhi[j], at_lo[j], at_hi[j], self.kkt_tol)
            z[cand[j[okj]]] = zj[okj]
            done[cand[j[okj]]] = True
        if not done.all():
            rest = ~done
            sub = ReducedLevel(prob.level, elems[rest], prob.damping, prob.c[rest], prob.C[rest],
                               prob.lo[rest], prob.hi[rest], f, prob.eq[rest], prob.active[rest])
            z[rest], iters[rest] = self.solve_reduced(sub, B)
        # The next call's guess: the frozen rows at a bound in this answer.
        memo[0][elems], memo[1][elems] = rows_at_bounds(prob.C[:, :f], z, prob.lo[:, :f], prob.hi[:, :f],
                                                        self.active_tol)
        return z, iters

    def _check_finite(self, z: np.ndarray, prob: ReducedLevel) -> None:
        # A status of "solved" with NaN/inf in the answer must not pass either
        # (one sum: NaN and inf propagate into it).
        if not math.isfinite(z.sum()):
            i = int(np.flatnonzero(~np.isfinite(z).all(axis=1))[0])
            raise SolverError(prob.level, int(prob.elems[i]), "non-finite solution", self.name)

    def _solve_pinned(self, p: int, elems: np.ndarray, B: int, q: np.ndarray, C: np.ndarray, lo: np.ndarray,
                      hi: np.ndarray, f: int, pinned: np.ndarray, eq: np.ndarray, act: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Solve in the null space of the pinned frozen rows (they keep their values)."""
        k, _, n = C.shape
        P = np.where(pinned[:, :, None], C[:, :f], 0.0)
        _, S, Vt = np.linalg.svd(P, full_matrices=True)
        smax = S[:, :1] if S.shape[1] else np.zeros((k, 1))
        rank = (S > self.rank_tol * np.maximum(smax, 1.0)).sum(axis=1)
        lo = lo.copy()
        hi = hi.copy()
        lo[:, :f][pinned] = -np.inf
        hi[:, :f][pinned] = np.inf
        q_new = q.copy()
        it = np.zeros(k, dtype=np.int64)
        for rk in np.unique(rank):
            sel = np.flatnonzero(rank == rk)
            r = n - int(rk)
            if r == 0:  # fully pinned: no freedom left, q̇ = q̇_prev
                continue
            N = np.ascontiguousarray(Vt[sel, n - r:, :].transpose(0, 2, 1))   # (k', n, r), orthonormal
            qs = q[sel]
            prob = ReducedLevel(p, elems[sel], self.damping, self.damping * np.matmul(qs[:, None, :], N)[:, 0, :],
                                np.matmul(C[sel], N), lo[sel], hi[sel], f, eq[sel], act[sel])
            z, its = self._solve_level(prob, B)
            q_new[sel] = qs + _bmv(N, z)
            it[sel] = its
        return q_new, it
