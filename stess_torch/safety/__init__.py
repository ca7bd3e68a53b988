"""The safe-exploration methods the hierarchy is compared with, on the same scenes and actions.

``safety=`` on every reach env id (single and vector; envs/methods.py) picks the action layer:

* ``stess``: the hierarchy (safety levels above the action); the safe ids' default.
* ``none``: joint limits only above the action (the ``*Unsafe`` ids' behaviour and default).
* ``penalty``: ``none`` with reward − w·cost (penalty.py).
* ``lagrangian``: ``none``; the learner gets r − λ·cost, λ from a cost limit (lagrangian.py,
  lagrangian_sb3.py).
* ``qp_filter``: the command projected onto the safety rows in one QP (qp_filter.py).
* ``atacom``: the command in the tangent space of the constraint manifold (atacom.py).

``lagrangian_sb3`` (the SB3 wrapper and callback) is not imported here: it needs stable-baselines3.
"""

from .atacom import Atacom, atacom_qdot, inequalities, slack, tangent_basis
from .lagrangian import LagrangeMultiplier
from .layers import METHODS, ConstraintRows, LayerStep, check_method, constraint_rows
from .penalty import check_weight, penalized
from .qp_filter import QPFilter, filter_qp

__all__ = ["METHODS", "Atacom", "ConstraintRows", "LagrangeMultiplier", "LayerStep", "QPFilter", "atacom_qdot",
           "check_method", "check_weight", "constraint_rows", "filter_qp", "inequalities", "penalized", "slack",
           "tangent_basis"]
