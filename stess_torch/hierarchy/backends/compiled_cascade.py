"""The cascade loop in C++ (``ProxsuiteBackend(compiled=True)``), and the Python re-solve of what it flags.

``_cascade.cpp`` runs ``CascadeBackend.solve`` with ``ProxsuiteBackend.solve_reduced``'s QPs
element by element: the same skip rule, widening, pinned-row null space, equality-level
guesses, warm starts, complementarity check, cold retry and polish (its module comment says
where it differs). At B = 1 the Python loop spends nearly all of its time in numpy calls
around one small QP; in C++ that overhead goes (benchmarks/bench.py, ``cascade_proxsuite_compiled_us``).

Threads: a batch of ``parallel_min`` elements or more is split over ``min(num_threads, B)``
threads, each taking a fixed contiguous run of elements; smaller ones run on the calling
thread, no thread started. Elements are independent (each has its own QPs and warm-start
state, and counts into its thread's counters, summed after the join), so an element's answer
is computed the same way whatever the thread count: the C++ answers, iteration counts and
counters are identical bit for bit for any ``num_threads``. (The elements it flags go to the
Python re-solve below, where a polish miss keeps ProxQP's own x: last bits that vary with where
ProxQP's workspace lies, one thread or several; seen on random infeasible test stacks.)

What the C++ cannot answer with a checked point (a QP still failing after its cold retry, a
polish whose KKT checks fail, a non-finite answer) it flags instead of answering; those
elements are solved again, whole, by a fresh cold Python ``ProxsuiteBackend`` with the same
options, which has the certified/DAQP/``SolverError`` path. Its answers are repeatable too.

Counters: ``retries`` and ``polish_misses`` add the C++ ones (a C++ polish miss is an element
handed to Python, not a kept ProxSuite answer) to the Python re-solves'; ``fallbacks`` counts
the elements re-solved in Python; ``certified`` and ``exact`` are the re-solves' alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from types import ModuleType
from typing import Any, Protocol

import numpy as np

from ..._extensions import load_extension as _load
from ...errors import InputError
from .base import CascadeBackend, LevelInfo, SolverError


class ProxsuiteOptions(Protocol):
    """What the C++ loop reads of the ``ProxsuiteBackend`` it serves (its options) and writes back (its
    counters): named here so that this module needs no import of the backend, which imports it."""

    damping: float
    skip_satisfied: bool
    rank_tol: float
    guess_active_set: bool
    warm_start: bool
    polish: bool
    kkt_tol: float
    complementarity_tol: float
    num_threads: int
    parallel_min: int
    record_levels: bool
    retries: int
    polish_misses: int
    fallbacks: int
    level_qdots: list[np.ndarray]

    def python_twin(self) -> CascadeBackend:
        """A fresh, cold Python backend with the same options: re-solves what the loop flags."""
        ...

__all__ = ["CASCADE_EXTENSION", "build_hint", "load_extension", "CompiledCascade"]

CASCADE_EXTENSION = f"{__package__}._cascade"

build_hint = ("build it with `pip install -e .` (its build requirements bring pybind11, cmeel-eigen and "
              "proxsuite's headers) or, in a checkout with those installed, `python setup.py build_ext --inplace`")


def load_extension() -> ModuleType:
    """The ``_cascade`` module; ``InputError`` naming how to build it when it is not built."""
    return _load(CASCADE_EXTENSION, "proxsuite backend: compiled=True", build_hint)


class CompiledCascade:
    """The C++ cascade of one ``ProxsuiteBackend`` (``backend``: its options, counters and fallback)."""

    def __init__(self, backend: ProxsuiteOptions, settings: dict[str, Any]) -> None:
        ext = load_extension()
        big = 2**31 - 1   # C++ ints; counts beyond that mean the same (no batch is that large)
        try:
            self._cc = ext.Cascade(backend.damping, backend.skip_satisfied, backend.rank_tol, backend.guess_active_set,
                                   backend.warm_start, backend.polish, backend.kkt_tol, backend.complementarity_tol,
                                   dict(settings), min(backend.num_threads, big), min(backend.parallel_min, big))
        except (ValueError, TypeError) as e:
            raise InputError(f"proxsuite backend, compiled=True: {e}") from None
        self._seen = (0, 0)   # C++ counters already added to the backend's

    def reset(self) -> None:
        self._cc.reset()

    def solve(self, backend: ProxsuiteOptions, As: Sequence[np.ndarray], los: Sequence[np.ndarray],
              ups: Sequence[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray], list[LevelInfo]]:
        """(q̇ (B,n), slacks, infos) like ``CascadeBackend.solve``; fills ``backend.level_qdots`` when recording."""
        record = backend.record_levels
        try:
            q, slacks, solved, iters, flagged, level_q = self._cc.solve(As, los, ups, record)
        except ValueError as e:   # shapes, NaN: the C++ names the argument
            raise InputError(str(e)) from None
        return self.finish(backend, As, los, ups, q, slacks, solved, iters, flagged, level_q)

    def step(self, backend: ProxsuiteOptions, plan: Any, q: np.ndarray, theta: np.ndarray,
             noise: np.ndarray | None) -> tuple[tuple[np.ndarray, list[np.ndarray], list[LevelInfo]], tuple]:
        """The one-call control step of ``plan`` (a ``_cascade.StepPlan``, hierarchy/compiled_step.py) on this
        cascade's state: ((q̇, slacks, infos) as ``solve`` gives them, (frames, ee, active, bad))."""
        backend.record_levels = False
        try:
            q_out, slacks, solved, iters, flagged, frames, As, los, ups, ee, active, bad = \
                self._cc.step(plan, q, theta, noise)
        except ValueError as e:   # shapes, NaN, a bad row: the C++ names the argument or the level
            raise InputError(str(e)) from None
        out = self.finish(backend, list(As), list(los), list(ups), q_out, list(slacks), solved, iters, flagged, None)
        return out, (frames, ee, active, bad)

    def finish(self, backend: ProxsuiteOptions, As: Sequence[np.ndarray], los: Sequence[np.ndarray],
               ups: Sequence[np.ndarray], q: np.ndarray, slacks: list[np.ndarray], solved: np.ndarray,
               iters: np.ndarray, flagged: np.ndarray, level_q: np.ndarray | None
               ) -> tuple[np.ndarray, list[np.ndarray], list[LevelInfo]]:
        """The counters, and the Python re-solve of the elements the C++ flagged."""
        record = backend.record_levels
        cc = self._cc
        backend.retries += cc.retries - self._seen[0]
        backend.polish_misses += cc.polish_misses - self._seen[1]
        self._seen = (cc.retries, cc.polish_misses)
        if flagged.any():
            elems = np.flatnonzero(flagged)
            sub = backend.python_twin()
            sub.record_levels = record
            try:
                q_b, slacks_b, infos_b = sub.solve([A[elems] for A in As], [lo[elems] for lo in los],
                                                   [up[elems] for up in ups])
            except SolverError as e:   # name the element of the whole batch, not of the re-solved ones
                raise SolverError(e.level, int(elems[e.batch_index]), e.status, e.backend,
                                  f"re-solved in Python after the compiled loop flagged it; {e}") from e
            q[elems] = q_b
            for p, (w, w_b, info_b) in enumerate(zip(slacks, slacks_b, infos_b, strict=True)):   # one per level each
                w[elems] = w_b
                solved[p, elems] = info_b.solved
                iters[p, elems] = info_b.iterations
                if record and level_q is not None:
                    level_q[p, elems] = sub.level_qdots[p]
            backend.fallbacks += len(elems)
            for name in ("retries", "polish_misses", "certified", "exact"):
                setattr(backend, name, getattr(backend, name) + getattr(sub, name))
        backend.level_qdots = list(level_q) if record and level_q is not None else []
        return q, slacks, [LevelInfo(s, it) for s, it in zip(solved, iters, strict=True)]   # (P, B) both
