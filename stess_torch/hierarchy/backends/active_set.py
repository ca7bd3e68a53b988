"""Exact answers to an equality level without a QP, when a guessed active set checks out.

A level whose own rows are all equalities (the movement level of every reach
and grasp hierarchy) is, in the reduced variables z,

    min ½ zᵀH z + gᵀz    s.t.  lo <= F z <= hi     (H = damping·I + M_EᵀM_E, F the frozen rows)

a strictly convex QP. If a set S of frozen rows is held at one bound each and
the point of the equality-constrained problem meets the KKT conditions of the
whole one (the other rows hold, every multiplier has the sign of its bound),
that point *is* the unique optimum. The cascade tries two guesses per element
before it calls the QP solver (base.py):

* S = ∅: one (r×r) linear solve; exact when no frozen row binds.
* S = the rows at a bound in the element's answer at this level on the previous
  call: consecutive control steps are close, so the set that bound then mostly
  binds now.

A guess that fails costs one small linear solve and the element goes to the QP
solver. (Repairing a failed guess, dropping wrong-signed rows and adding the
most violated one, did not pay: on a recorded Exp 2 sequence a solve took
0.65 ms with this one guess and 0.67-0.72 ms with one to seven repairs.)
The checks use the QP backends' own accuracy (``tol``, absolute, like ProxQP's
eps_abs) on the residuals of the rows in S and on stationarity; the rows outside
S must hold exactly and the multipliers' signs are checked without tolerance.
So an accepted point is the optimum to the accuracy the QP would give, whatever
the guess was; the guesses only decide how often the QP is needed.
"""

from __future__ import annotations

import numpy as np

__all__ = ["equality_cost", "unconstrained_optimum", "active_set_optimum", "rows_at_bounds", "polish",
           "polish_one", "multiplier_gaps"]


_and = np.logical_and.reduce


def _bmv(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.matmul(A, x[:, :, None])[:, :, 0]


def _within(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    # NaN fails both tests.
    return np.logical_and.reduce((v >= lo) & (v <= hi), axis=1)


def equality_cost(damping: float, c: np.ndarray, M: np.ndarray, lo: np.ndarray, eq: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """H (k,r,r), g (k,r) of ½·damping·‖z‖² + cᵀz + ½‖M_E z - b_E‖² (b_E = lo on the rows ``eq``)."""
    Me = np.where(eq[:, :, None], M, 0.0)
    be = np.where(eq, lo, 0.0)
    MeT = Me.transpose(0, 2, 1)
    H = np.matmul(MeT, Me)
    r = H.shape[1]
    H[:, np.arange(r), np.arange(r)] += damping
    return H, c - _bmv(MeT, be)


def unconstrained_optimum(H: np.ndarray, g: np.ndarray, F: np.ndarray, lo: np.ndarray, hi: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
    """z = -H⁻¹g and (k,) whether it meets every frozen row lo <= F z <= hi."""
    z = -np.linalg.solve(H, g[:, :, None])[:, :, 0]
    return z, _within(_bmv(F, z), lo, hi)


def _solve_each(K: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Batched solve; elements with a singular K (dependent rows in S) give NaN."""
    try:
        return np.linalg.solve(K, rhs[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        out = np.full(rhs.shape, np.nan)
        for i in range(len(K)):
            try:
                out[i] = np.linalg.solve(K[i], rhs[i])
            except np.linalg.LinAlgError:
                pass
        return out


def active_set_optimum(H: np.ndarray, g: np.ndarray, F: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                       at_lo: np.ndarray, at_hi: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """The KKT point with the rows ``at_lo`` held at lo and ``at_hi`` at hi, and (k,) whether it is optimal.

    One fixed-size KKT system per element, [[H, Dᵀ], [D, -(I - diag s)]] [z; λ] =
    [-g; s·b] with D = diag(s) F: a row outside S (s = 0) only gets λ = 0.
    """
    k, f, r = F.shape
    s = at_lo | at_hi
    sf = s.astype(float)
    D = F * sf[:, :, None]
    K = np.zeros((k, r + f, r + f))
    K[:, :r, :r] = H
    K[:, :r, r:] = D.transpose(0, 2, 1)
    K[:, r:, :r] = D
    K[:, np.arange(r, r + f), np.arange(r, r + f)] = sf - 1.0
    b = np.where(at_lo, lo, np.where(at_hi, hi, 0.0))
    x = _solve_each(K, np.concatenate([-g, b], axis=1))
    z, lam = x[:, :r], x[:, r:]
    v = _bmv(F, z)
    stationarity = _bmv(H, z) + g + _bmv(D.transpose(0, 2, 1), lam)
    ok = np.abs(stationarity).max(axis=1) <= tol
    ok &= np.where(s, np.abs(v - b), 0.0).max(axis=1, initial=0.0) <= tol   # initial: no rows at all
    # The rows outside S hold exactly (NaN, from a singular K, fails).
    ok &= _within(np.where(s, 0.0, v), np.where(s, 0.0, lo), np.where(s, 0.0, hi))
    # λ enters as +λ·F_i: a row held at its lower bound pushes up (λ <= 0), at its upper one down.
    ok &= ~np.logical_or.reduce((at_lo & (lam > 0)) | (at_hi & (lam < 0)) | (at_lo & at_hi), axis=1)
    return z, ok


def rows_at_bounds(F: np.ndarray, z: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(k,f) masks of the frozen rows at their lower / upper bound at z (within ``tol``, relative above 1)."""
    v = _bmv(F, z)
    return (np.isfinite(lo) & (np.abs(v - lo) <= tol * np.maximum(1.0, np.abs(lo))),
            np.isfinite(hi) & (np.abs(v - hi) <= tol * np.maximum(1.0, np.abs(hi))))


def polish(H: np.ndarray, g: np.ndarray, C: np.ndarray, lo: np.ndarray, hi: np.ndarray, x: np.ndarray, y: np.ndarray,
           tol: float, active_tol: float = 1e-6, y_min: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """The exact optimum of min ½xᵀHx + gᵀx s.t. lo <= C x <= hi at the active set an
    approximate answer (x, multipliers y: > 0 at hi, < 0 at lo) identifies, and (k,) whether it checks out.

    A row is taken as held when its multiplier is not numerically zero (|y| > ``y_min``;
    ProxQP leaves 1e-40..1e-90 on free rows) and it is within ``active_tol`` (relative above 1)
    of the bound the multiplier belongs to (loose: ProxQP leaves held rows up to 1e-8 off
    their bound on the Exp 2 levels; at 1e-9 one answer in ~200 missed a row). The answer is then a
    function of the problem and that set only, so it no longer depends on the solver's last bits (ProxSuite's
    AVX2/AVX-512 builds give answers 1e-13 apart depending on where their workspace lies
    in memory: docs/scale.md, "Bit for bit"); the KKT checks are active_set_optimum's.
    """
    v = _bmv(C, x)
    at_hi = (y > y_min) & (hi - v <= active_tol * np.maximum(1.0, np.abs(hi)))
    at_lo = (y < -y_min) & (v - lo <= active_tol * np.maximum(1.0, np.abs(lo)))
    return active_set_optimum(H, g, C, lo, hi, at_lo, at_hi, tol)


def multiplier_gaps(C: np.ndarray, lo: np.ndarray, hi: np.ndarray, x: np.ndarray, y: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(C x, y > 0, distance of each row from the bound its multiplier belongs to) of one answer:
    what the complementarity check and ``polish_one`` both read, computed once."""
    v = C @ x
    up = y > 0
    return v, up, np.where(up, hi - v, v - lo)


def polish_one(H: np.ndarray, g: np.ndarray, C: np.ndarray, lo: np.ndarray, hi: np.ndarray, x: np.ndarray,
               y: np.ndarray, tol: float, active_tol: float = 1e-6, y_min: float = 1e-12,
               gaps: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, bool]:
    """``polish`` for one QP (H (n,n), C (m,n), ...), in few numpy calls (it runs on every
    ProxSuite answer at B=1): a KKT system over the held rows only, whose residual covers
    stationarity and the held rows at once. The held set is chosen as in ``polish`` up to
    the tolerance's scale (here relative to the row's value). ``gaps``: ``multiplier_gaps``
    of (x, y) when the caller has them."""
    v, up, dist = multiplier_gaps(C, lo, hi, x, y) if gaps is None else gaps
    S = ((np.abs(y) > y_min) & (dist <= active_tol * (1.0 + np.abs(v)))).nonzero()[0]
    n, s = len(x), len(S)
    up = up[S]
    b = np.where(up, hi[S], lo[S])
    K = np.zeros((n + s, n + s))
    K[:n, :n] = H
    if s:
        CS = C[S]
        K[:n, n:] = CS.T
        K[n:, :n] = CS
    rhs = np.concatenate((-g, b))
    try:
        sol = np.linalg.solve(K, rhs)
    except np.linalg.LinAlgError:   # dependent held rows
        return x, False
    xp = sol[:n]
    vp = C @ xp
    vp[S] = b   # held rows: checked by the residual
    # NaN fails every comparison (and propagates through the max). Ufunc reductions: the
    # ndarray.max / np.all wrappers cost more than the work on these few rows.
    ok = bool(np.maximum.reduce(np.abs(K @ sol - rhs)) <= tol and _and((vp >= lo) & (vp <= hi))
              and _and(np.where(up, sol[n:], -sol[n:]) >= 0))
    return xp, ok
