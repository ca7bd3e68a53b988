"""Batched roll-outs: policy → task dynamics → cascade → q̇ → simulator → next state.

Each batch element has its own parameters (B,P) and exploration noise (B,P), so
the roll-outs of several trials, and a trial's learning and evaluation
roll-outs, advance together through one FK pass, one cascade and one
simulator step per control period.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class RolloutBatch:
    q: torch.Tensor               # (B,T,n) configuration at the start of each control step
    ee: torch.Tensor              # (B,T,3) end-effector position at the start of each step
    qdot: torch.Tensor            # (B,T,n) commanded joint velocities
    active: torch.Tensor          # (B,T) most active parameter group (RBF kernel) per step
    final_q: torch.Tensor         # (B,n) after the last step
    final_ee: torch.Tensor        # (B,3)
    collided: torch.Tensor        # (B,) bool: the simulator saw contact
    collision_step: torch.Tensor  # (B,) long, -1 without collision
    min_clearance: torch.Tensor   # (B,) smallest robot–obstacle signed distance (m)
    safety_slack: torch.Tensor    # (B,) largest slack of a safety level (0: every safety task met)


def exploring_policy(policy, base: torch.Tensor, noise: torch.Tensor | None, log: list):
    """A callable x (B,d) -> ė* (B,D) for the policy slot: π(x; θ_b + ε_b,t) per element b.

    For a local policy only the most active kernel's parameters carry the noise at
    each step (PoWER's time-invariant exploration); for a global one all do. The
    active group of every step is appended to ``log``.
    """
    groups = policy.exploration_groups()

    def act(x: torch.Tensor) -> torch.Tensor:
        active = policy.active_group(x)
        log.append(active)
        if noise is None:
            theta = base
        elif policy.local_exploration:
            theta = base + (groups.unsqueeze(0) == active.unsqueeze(1)).to(noise.dtype) * noise
        else:
            theta = base + noise
        return policy.forward_flat(x, theta)

    return act


def rollout(setup, sim, policy, base: torch.Tensor, noise: torch.Tensor | None, steps: int) -> RolloutBatch:
    """Run ``steps`` control steps of B roll-outs from ``setup.q0``.

    base (B,P): parameters per roll-out; noise (B,P) or None. An element whose
    arm touches an obstacle stops there (q̇ = 0 from the next step on).
    """
    B = base.shape[0]
    robot, hierarchy = setup.robot, setup.hierarchy
    n = robot.n_dof
    log: list[torch.Tensor] = []
    setup.policy_slot.set_policy(exploring_policy(policy, base, noise, log))
    q = sim.reset(setup.q0.expand(B, n).clone())
    qs = torch.empty(B, steps, n, dtype=torch.float64)
    ees = torch.empty(B, steps, 3, dtype=torch.float64)
    qdots = torch.empty(B, steps, n, dtype=torch.float64)
    collided = torch.zeros(B, dtype=torch.bool)
    collision_step = torch.full((B,), -1, dtype=torch.long)
    min_clear = sim.min_clearance().clone()
    slack = torch.zeros(B, dtype=torch.float64)
    for t in range(steps):
        step = hierarchy.step(q)
        qdot = step.qdot.masked_fill(collided.unsqueeze(1), 0.0)
        qs[:, t], ees[:, t], qdots[:, t] = q, step.kinematics.ee_position(), qdot
        for worst in step.violations.values():
            slack = torch.maximum(slack, worst)
        q = sim.step(qdot)
        clear = sim.min_clearance()
        min_clear = torch.minimum(min_clear, clear)
        hit = (clear < 0) & ~collided
        collision_step[hit] = t
        collided |= hit
    final_ee = robot.kinematics(q).ee_position()
    return RolloutBatch(qs, ees, qdots, torch.stack(log, 1), q.clone(), final_ee, collided, collision_step,
                        min_clear, slack)
