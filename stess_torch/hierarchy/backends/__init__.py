"""Cascade backends: one module per solver, all running the loop of ``base.py``.

Imported lazily so that a missing optional solver only fails when it is asked for.
"""

from __future__ import annotations

from typing import Any

from ...errors import InputError
from .base import CascadeBackend, LevelInfo, ReducedLevel, SolverError

__all__ = ["BACKENDS", "make_backend", "CascadeBackend", "LevelInfo", "ReducedLevel", "SolverError"]

BACKENDS = ("proxsuite", "daqp", "naive")


def make_backend(name: str, **options: Any) -> CascadeBackend:
    """Instantiate backend ``name`` ("proxsuite", "daqp" or "naive") with ``options``."""
    cls: type[CascadeBackend]
    if name == "proxsuite":
        from .proxsuite_backend import ProxsuiteBackend
        cls = ProxsuiteBackend
    elif name == "daqp":
        from .daqp_backend import DaqpBackend
        cls = DaqpBackend
    elif name == "naive":
        from .naive_backend import NaiveBackend
        cls = NaiveBackend
    else:
        raise InputError(f"unknown cascade backend {name!r}; choose one of {BACKENDS}")
    return cls(**options)
