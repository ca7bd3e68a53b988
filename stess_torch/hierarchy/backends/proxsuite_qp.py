"""ProxSuite's dense QP objects as the ProxSuite backend uses them.

proxsuite ships no type information (its imports are untyped), so these Protocols name
what ``proxsuite_backend.py`` and ``proxsuite_answers.py`` read and call of a
``proxsuite.proxqp.dense.QP`` (or a ``BatchQP`` slot), and nothing more.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["QPStatus", "QPInfo", "QPResults", "QPSettings", "QPModel", "DenseQP"]


class QPStatus(Protocol):
    """A ``QPSolverOutput`` value: compared with ``PROXQP_SOLVED``, named in errors."""

    @property
    def name(self) -> str: ...


class QPInfo(Protocol):
    """``results.info``: the solve's status, iterations, last penalty and residuals."""

    status: QPStatus
    iter: int
    mu_in: float
    pri_res: float
    dua_res: float


class QPResults(Protocol):
    """``qp.results``: the primal point x (z, w) and the box rows' multipliers z."""

    x: np.ndarray
    z: np.ndarray
    info: QPInfo


class QPSettings(Protocol):
    """``qp.settings``: the backend also sets any other attribute its ``settings`` name."""

    eps_abs: float
    eps_duality_gap_abs: float
    initial_guess: object


class QPModel(Protocol):
    """``qp.model``: the QP's own (unscaled) copy of its data, ProxSuite's names."""

    H: np.ndarray
    g: np.ndarray
    C: np.ndarray
    l: np.ndarray  # noqa: E741 (ProxSuite's name)
    u: np.ndarray


class DenseQP(Protocol):
    """A dense QP: min ½xᵀHx + gᵀx s.t. l <= Cx <= u (no equality block: A and b are None)."""

    settings: QPSettings
    model: QPModel
    results: QPResults

    def init(self, H: np.ndarray, g: np.ndarray, A: None, b: None, C: np.ndarray, lo: np.ndarray,
             hi: np.ndarray, /) -> None: ...   # positional: ProxSuite's l and u

    def update(self, *, H: np.ndarray | None, g: np.ndarray, C: np.ndarray, l: np.ndarray,  # noqa: E741 (keyword)
               u: np.ndarray, mu_eq: float = ..., mu_in: float = ...) -> None: ...

    def solve(self) -> None: ...
