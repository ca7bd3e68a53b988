"""Cascade backends: one module per solver, all running the loop of ``base.py``.

Imported lazily so that a missing optional solver only fails when it is asked for.
"""

from __future__ import annotations

from ...errors import InputError
from .base import CascadeBackend, LevelInfo, ReducedLevel, SolverError

__all__ = ["BACKENDS", "make_backend", "CascadeBackend", "LevelInfo", "ReducedLevel", "SolverError"]

BACKENDS = ("proxsuite", "daqp", "naive")


def make_backend(name: str, **options) -> CascadeBackend:
    """Instantiate backend ``name`` ("proxsuite", "daqp" or "naive") with ``options``."""
    if name == "proxsuite":
        from .proxsuite_backend import ProxsuiteBackend as cls
    elif name == "daqp":
        from .daqp_backend import DaqpBackend as cls
    elif name == "naive":
        from .naive_backend import NaiveBackend as cls
    else:
        raise InputError(f"unknown cascade backend {name!r}; choose one of {BACKENDS}")
    return cls(**options)
