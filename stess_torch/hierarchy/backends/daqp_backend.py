"""DAQP backend: one warm-started ``daqp.Model`` per level and batch element.

Formulation "soft" (default): DAQP's soft constraints carry the slack, so a
level is a QP in z alone: frozen rows hard (sense 0), this level's rows soft
(sense 8). With per-row weights from ``Model.soft_weights`` DAQP adds
½(1/ρ_j)·s_j² for row j in the row's own units (measured; ``daqp.solve``'s scalar
``rho_soft`` instead divides by a_j H⁻¹ a_jᵀ), so with the cost scaled by
1/damping (H = I, better conditioned for DAQP) ρ_j = damping is exactly eq. 5.
Formulation "slack": the textbook QP in (z, w) with hard rows [M, -I].

Warm start: ``Model.update`` keeps the previous step's active set.

DAQP's own hierarchical mode (``break_points``) is *not* eq. 5: it minimizes
the slacks lexicographically and regularizes q̇ only at the end, the damping -> 0
limit (differences of order damping, whatever H or rho_soft); it is the speed
floor in benchmarks/bench_cascade.py, not a backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import daqp
import numpy as np

from ...errors import InputError
from .base import CascadeBackend, ReducedLevel, SolverError

__all__ = ["DaqpBackend"]

_INF = 1e30                     # DAQP's infinity
_HARD, _EQ, _SOFT = 0, 5, 8     # DAQP sense flags
_OK = (1, 2)                    # optimal; optimal with some soft constraints violated
_EXITFLAGS = {-1: "infeasible", -2: "cycling", -3: "unbounded", -4: "iteration limit",
              -5: "nonconvex", -6: "overdetermined initial active set", -7: "time limit"}

# A formulation's arrays for k elements: H, g, A, lo, hi, sense, per-row soft weights (None: slack form).
_Data = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]


class DaqpBackend(CascadeBackend):
    """Eq. 5 level by level with DAQP. ``settings`` go to ``Model.settings``
    (e.g. ``iter_limit``, ``primal_tol``).

    A failed solve climbs a ladder of cold re-solves before ``SolverError``:
    (1) the same problem (a stale active set must not decide); (2) primal_tol
    ``fallback_primal_tol``; (3) the other formulation at that tolerance. At
    primal_tol 1e-9 DAQP calls some degenerate frozen vertices (more active rows
    than free directions; all feasible, z = 0) infeasible: 5 in 200 random
    hierarchies; and a vertex that is the whole frozen set (seen once in 1200)
    defeats the soft formulation at any tolerance but not the slack one.
    ``retries`` counts the element-solves that needed the ladder.

    ``guess_active_set`` is off by default: DAQP warm-starts its own active set
    and solves these small QPs faster than the guesses' numpy (a recorded Exp 2
    sequence at B=20: 0.19 ms a step without, 0.45 ms with).
    """

    name = "daqp"

    def __init__(self, damping: float = 1e-4, skip_satisfied: bool = True, rank_tol: float = 1e-10,
                 guess_active_set: bool = False,
                 warm_start: bool = True, formulation: str = "soft", fallback_primal_tol: float = 1e-6,
                 **settings: Any) -> None:
        super().__init__(damping, skip_satisfied, rank_tol, guess_active_set)
        if formulation not in ("soft", "slack"):
            raise InputError(f"daqp backend: formulation must be 'soft' or 'slack', got {formulation!r}")
        self.warm_start = bool(warm_start)
        self.formulation = formulation
        # "auto"/false (the fastest available / the reference) is DAQP's own loop: it has no compiled one.
        # True (+solver.compiled=true on a run whose solver is DAQP, the grasp experiments) cannot be met.
        if settings.get("compiled", False) in (False, "auto"):
            settings.pop("compiled", None)
        else:
            raise InputError("daqp backend: 'compiled' is an option of the proxsuite backend only (its level loop "
                             "in C++); use solver=proxsuite with it, or leave it out")
        bad = sorted(set(settings) - set(daqp.Model().settings))
        if bad:
            raise InputError(f"daqp backend: unknown settings {bad}")
        # primal_tol bounds how far an inactive row may be violated; 1e-9 keeps the
        # answer within ~1e-8 of eq. 5 on the test hierarchies.
        self.settings = {"primal_tol": 1e-9, **settings}
        self.fallback_primal_tol = float(fallback_primal_tol)
        self.retries = 0
        self._models: dict[int, list[list[Any] | None]] = {}   # level -> per batch element [signature, Model] or None
        # constant soft-form arrays per shape
        self._const: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def reset(self) -> None:
        super().reset()
        self._models.clear()

    def forget(self, elems: Sequence[int]) -> None:
        super().forget(elems)
        for cache in self._models.values():
            for b in elems:
                cache[int(b)] = None

    # -- problem data per formulation (cost scaled by 1/damping: H = I on z) ------------
    def _soft(self, prob: ReducedLevel) -> _Data:
        k, rows, r = prob.C.shape
        key = (k, rows, r, prob.f)
        const = self._const.get(key)
        if const is None:
            sense = np.full((k, rows), _HARD, dtype=np.int32)
            sense[:, prob.f:] = _SOFT
            const = self._const[key] = (np.eye(r), sense, np.full(rows, prob.damping))
        H, sense, rho = const
        # DAQP reads ±inf as inactive; setup/update copy the arrays.
        return H, prob.c / prob.damping, prob.C, prob.lo, prob.hi, sense, rho

    def _slack(self, prob: ReducedLevel) -> _Data:
        k, rows, r = prob.C.shape
        f, m = prob.f, rows - prob.f
        A = np.zeros((k, rows, r + m))
        A[:, :, :r] = prob.C
        A[:, np.arange(f, rows), np.arange(r, r + m)] = -1.0
        sense = np.full((k, rows), _HARD, dtype=np.int32)
        sense[:, f:][prob.eq] = _EQ
        H = np.diag(np.concatenate([np.ones(r), np.full(m, 1.0 / prob.damping)]))
        g = np.concatenate([prob.c / prob.damping, np.zeros((k, m))], axis=1)
        return H, g, A, prob.lo, prob.hi, sense, None

    def _new_model(self, H: np.ndarray, g: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   sense: np.ndarray, rho: np.ndarray | None, settings: dict[str, Any]) -> tuple[Any, int]:
        mdl = daqp.Model()
        flag, _ = mdl.setup(H, g, A, hi, lo, sense)
        if flag < 0:
            return mdl, flag
        mdl.settings = settings
        if rho is not None:
            mdl.soft_weights(rho_l=rho, rho_u=rho)
        return mdl, 0

    @staticmethod
    def _run(mdl: Any, flag: int) -> tuple[np.ndarray | None, int, dict[str, Any] | None]:
        if flag < 0:
            return None, flag, None
        x, _, ef, info = mdl.solve()
        return x, ef, info

    def _retry(self, prob: ReducedLevel, j: int, data: _Data
               ) -> tuple[np.ndarray | None, int, dict[str, Any] | None]:
        self.retries += 1
        loose = {**self.settings, "primal_tol": self.fallback_primal_tol}
        other = self._slack if self.formulation == "soft" else self._soft
        rungs = [(data, self.settings), (data, loose), (other(prob), loose)]
        for (H, g, A, lo, hi, sense, rho), settings in rungs:
            x, ef, info = self._run(*self._new_model(H, g[j], A[j], lo[j], hi[j], sense[j], rho, settings))
            if ef in _OK:
                break
        return x, ef, info

    def solve_reduced(self, prob: ReducedLevel, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
        k, rows, r = prob.C.shape
        f, m = prob.f, rows - prob.f
        data = self._soft(prob) if self.formulation == "soft" else self._slack(prob)
        H, g, A, lo, hi, sense, rho = data
        sig0 = (self.formulation, r, f, m)
        cache = self._models.get(prob.level)
        if cache is None or len(cache) != batch_size:
            cache = self._models[prob.level] = [None] * batch_size
        z = np.empty((k, r))
        iters = np.empty(k, dtype=np.int64)
        for j, b in enumerate(prob.elems.tolist()):
            # The slack form's equality flags are part of its shape.
            sig = sig0 if rho is not None else sig0 + (sense[j].tobytes(),)
            ent = cache[b]
            if ent is None or ent[0] != sig or not self.warm_start:
                mdl, flag = self._new_model(H, g[j], A[j], lo[j], hi[j], sense[j], rho, self.settings)
                cache[b] = ent = [sig, mdl]
            else:
                flag = ent[1].update(f=g[j], A=A[j], bupper=hi[j], blower=lo[j])
            x, ef, info = self._run(ent[1], flag)
            if ef not in _OK:
                x, ef, info = self._retry(prob, j, data)
                cache[b] = None   # the next step starts from a fresh model
                if ef not in _OK:
                    raise SolverError(prob.level, b, f"{ef} ({_EXITFLAGS.get(ef, 'unknown')})", self.name)
            assert x is not None and info is not None   # ef in _OK: the model ran
            z[j] = x[:r]
            iters[j] = info["iterations"]
        return z, iters
