"""Operational-space policies ė* = π(x; θ) and the layouts of their RBF kernels."""

from .base import DEFAULT_DTYPE, Policy
from .kernels import (
    SurfaceGrid,
    cylinder_grid,
    grid_centers,
    grid_for_count,
    plane_basis,
    plane_coordinates,
    plane_grid,
)
from .mlp import ContextMLPPolicy, MLPPolicy
from .module import ModulePolicy
from .rbf import RBFPolicy, default_sigma

__all__ = [
    "DEFAULT_DTYPE",
    "Policy",
    "RBFPolicy",
    "MLPPolicy",
    "ContextMLPPolicy",
    "ModulePolicy",
    "default_sigma",
    "SurfaceGrid",
    "grid_centers",
    "grid_for_count",
    "plane_grid",
    "plane_basis",
    "plane_coordinates",
    "cylinder_grid",
]
