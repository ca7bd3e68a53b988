"""Experiment kinds: ``exp.kind`` -> the runner class that runs it."""

from __future__ import annotations

from ..errors import ConfigError
from .global_reach import GlobalReachRunner
from .grasp import GraspRunner
from .runner import TrialRunner

__all__ = ["KINDS", "runner_class"]

KINDS: dict[str, type[TrialRunner]] = {"reach": TrialRunner, "grasp": GraspRunner, "reach_global": GlobalReachRunner}


def runner_class(cfg) -> type[TrialRunner]:
    """The runner for ``exp.kind``; every learner runs through it (the learner is a plug-in, not a kind)."""
    kind = cfg.exp.get("kind")
    if kind not in KINDS:
        raise ConfigError(f"exp.kind {kind!r} has no runner; available: {sorted(KINDS)}")
    return KINDS[kind]
