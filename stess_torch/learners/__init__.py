"""Policy-search learners working on a policy's flat parameter vector (ask/tell)."""

from .power import PoWER, Exploration

__all__ = ["PoWER", "Exploration"]
