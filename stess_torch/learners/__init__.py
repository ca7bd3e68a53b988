"""Policy-search learners behind one protocol (``base.Learner``): PoWER, GradientLearner, CEM."""

from .base import Learner, Outcome, Proposal
from .cem import CEM
from .gradient import GradientLearner
from .power import Exploration, PoWER

__all__ = ["Learner", "Proposal", "Outcome", "PoWER", "Exploration", "GradientLearner", "CEM"]
