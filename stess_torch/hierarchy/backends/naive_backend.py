"""Naive backend: every level of every element rebuilt from scratch through qpsolvers.

This is how a per-step rebuild (as in HiQP) drives its solver: the textbook QP in
x = (z, w) with G x <= h and A x = b, handed to ``qpsolvers.solve_problem``
(solver "proxqp") each call, no warm start, no object reuse, and by default no
skipping of levels. It shares the exact reduction of base.py (so it agrees with
the other backends on rank-deficient stacks) and is the benchmark baseline.

qpsolvers cannot pass ProxQP's ``eps_primal_inf``, and with its default (1e-4)
ProxQP calls some feasible levels "primal infeasible" (z = 0 is feasible, so
the verdict is false; 14 of 300 random hierarchies; neither widening the frozen
rows by up to 1e-6, rescaling the cost nor other ProxQP options cured all).
Only such a verdict is handed, unchanged, to ``fallback`` (qpsolvers' "daqp",
an active-set solver); only if that fails too is ``SolverError`` raised.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from qpsolvers import Problem, Solution, solve_problem

from .base import CascadeBackend, ReducedLevel, SolverError

__all__ = ["NaiveBackend"]

DEFAULT_SETTINGS = {"eps_abs": 1e-11, "eps_rel": 0.0, "check_duality_gap": True,
                    "eps_duality_gap_abs": 1e-11, "eps_duality_gap_rel": 0.0, "max_iter": 5000}


def _status(sol: Solution) -> str:
    info = sol.extras.get("info") if isinstance(sol.extras, dict) else None
    status = getattr(info, "status", None)
    return getattr(status, "name", str(status) if status is not None else "not found")


class NaiveBackend(CascadeBackend):
    """Eq. 5 with a fresh ``qpsolvers`` (proxqp) solve per level and element.
    ``solver`` picks another qpsolvers solver; ``settings`` go to it."""

    name = "naive"

    def __init__(self, damping: float = 1e-4, skip_satisfied: bool = False, rank_tol: float = 1e-10,
                 guess_active_set: bool = False,
                 solver: str = "proxqp", fallback: str | None = "daqp", **settings: Any) -> None:
        super().__init__(damping, skip_satisfied, rank_tol, guess_active_set)
        self.solver = solver
        self.fallback = fallback
        self.settings = {**DEFAULT_SETTINGS, **settings} if solver == "proxqp" else dict(settings)

    def solve_reduced(self, prob: ReducedLevel, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        k, f, r = prob.F.shape
        m = prob.M.shape[1]
        z = np.empty((k, r))
        iters = np.zeros(k, dtype=np.int64)
        for j, b in enumerate(prob.elems):
            P = np.diag(np.concatenate([np.full(r, self.damping), np.ones(m)]))
            q = np.concatenate([prob.c[j], np.zeros(m)])
            rows = np.zeros((f + m, r + m))
            rows[:f, :r] = prob.F[j]
            rows[f:, :r] = prob.M[j]
            rows[f:, r:] = -np.eye(m)
            lo = np.concatenate([prob.F_lo[j], prob.M_lo[j]])
            hi = np.concatenate([prob.F_hi[j], prob.M_hi[j]])
            eq = lo == hi
            up = ~eq & np.isfinite(hi)
            dn = ~eq & np.isfinite(lo)
            G = np.concatenate([rows[up], -rows[dn]])
            h = np.concatenate([hi[up], -lo[dn]])
            problem = Problem(P, q, G if len(h) else None, h if len(h) else None,
                              rows[eq] if eq.any() else None, lo[eq] if eq.any() else None)
            sol = solve_problem(problem, solver=self.solver, **self.settings)
            if not sol.found and self.fallback and "INFEASIBLE" in _status(sol):
                sol = solve_problem(problem, solver=self.fallback)
            if not sol.found:
                raise SolverError(prob.level, int(b), _status(sol), self.name)
            assert sol.x is not None   # sol.found: qpsolvers filled x
            z[j] = sol.x[:r]
            info = sol.extras.get("info") if isinstance(sol.extras, dict) else None
            iters[j] = getattr(info, "iter", 0)
        return z, iters
