"""stess_torch: Safe-To-Explore State Spaces for policy search on robot arms.

A skill is split into prioritized tasks; a cascade of QPs turns them into joint
velocities so that lower levels (the learned movement policies) act only in the
null space of higher ones (joint limits, obstacle avoidance, projections).
"""

__version__ = "0.1.0"
