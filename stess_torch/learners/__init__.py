"""Policy-search learners: PoWER (ask/tell over a policy's flat parameters), GradientLearner (analytic policy gradient)."""

from .gradient import GradientLearner
from .power import Exploration, PoWER

__all__ = ["PoWER", "Exploration", "GradientLearner"]
