"""Strict task-priority cascade of QPs (paper section II-A, eq. 5)."""

from .backends import BACKENDS, LevelInfo, SolverError
from .cascade import CascadeSolution, CascadeSolver, solve_cascade
from .level import Level
from .task_hierarchy import HierarchyStep, SafetyViolation, TaskHierarchy

__all__ = ["Level", "solve_cascade", "CascadeSolver", "CascadeSolution", "SolverError", "LevelInfo", "BACKENDS",
           "TaskHierarchy", "HierarchyStep", "SafetyViolation"]
