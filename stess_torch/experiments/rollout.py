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
    nan_step: torch.Tensor | None = None  # (B,) long: first step with a non-finite policy output, -1 without


def exploring_policy(policy, base: torch.Tensor, noise: torch.Tensor | None, log: list, bad_log: list | None = None):
    """A callable x (B,d) -> ė* (B,D) for the policy slot: π(x; θ_b + ε_b,t) per element b.

    For a local policy only the most active kernel's parameters carry the noise at
    each step (PoWER's time-invariant exploration); for a global one all do. The
    active group of every step is appended to ``log``. With ``bad_log``, a row
    with a non-finite output is replaced by 0 (so that the cascade still solves)
    and the (B,) mask of such rows is appended to ``bad_log``: the roll-out stops
    those elements.
    """

    def act(x: torch.Tensor) -> torch.Tensor:
        y, active = policy.explore(x, base, noise)
        log.append(active)
        if bad_log is not None:
            bad = ~torch.isfinite(y).all(dim=1)
            bad_log.append(bad)
            if bad.any():
                y = y.masked_fill(bad.unsqueeze(1), 0.0)
        return y

    return act


def rollout(setup, sim, policy, base: torch.Tensor, noise: torch.Tensor | None, steps: int) -> RolloutBatch:
    """Run ``steps`` control steps of B roll-outs from ``setup.q0``.

    base (B,P): parameters per roll-out; noise (B,P) or None. An element whose
    arm touches an obstacle stops there (q̇ = 0 from the next step on); one whose
    policy output is not finite stops at once (q̇ = 0 from that step on,
    ``nan_step`` records when).

    The cascade's warm starts are dropped first, so that a roll-out's result
    depends only on its own inputs, not on what the solver saw before: a resumed
    run then repeats an uninterrupted one exactly.
    """
    B = base.shape[0]
    robot, hierarchy = setup.robot, setup.hierarchy
    n = robot.n_dof
    log: list[torch.Tensor] = []
    bad_log: list[torch.Tensor] = []
    setup.policy_slot.set_policy(exploring_policy(policy, base, noise, log, bad_log))
    hierarchy.solver.reset()
    q = sim.reset(setup.q0.expand(B, n).clone())
    dev = q.device
    qs = torch.empty(B, steps, n, dtype=torch.float64, device=dev)
    ees = torch.empty(B, steps, 3, dtype=torch.float64, device=dev)
    qdots = torch.empty(B, steps, n, dtype=torch.float64, device=dev)
    collided = torch.zeros(B, dtype=torch.bool, device=dev)
    stopped = torch.zeros(B, dtype=torch.bool, device=dev)   # collided or NaN: q̇ = 0
    collision_step = torch.full((B,), -1, dtype=torch.long, device=dev)
    nan_step = torch.full((B,), -1, dtype=torch.long, device=dev)
    adopt = getattr(sim, "adopt_kinematics", None)   # KinematicSim: reuse the hierarchy's FK for clearances
    slack = torch.zeros(B, dtype=torch.float64, device=dev)
    # The hierarchy's step at q_t is computed before q_t's collision check, so that
    # the simulator can take its sphere centres from that step's FK.
    step = hierarchy.step(q)
    if adopt is not None:
        adopt(step.kinematics)
    min_clear = sim.min_clearance().clone()
    for t in range(steps):
        if bad_log and bool(bad_log[-1].any()):   # the policy's output in ``step``
            new = bad_log[-1].to(dev) & (nan_step < 0)
            nan_step[new] = t
            stopped |= new
        # Book-keeping on the simulator's device (PyBullet: CPU; KinematicSim: the robot's).
        qdot = step.qdot.to(dev).masked_fill(stopped.unsqueeze(1), 0.0)
        qs[:, t], ees[:, t], qdots[:, t] = q, step.kinematics.ee_position().to(dev), qdot
        for worst in step.violations.values():
            slack = torch.maximum(slack, worst.to(dev))
        q = sim.step(qdot)
        if t + 1 < steps:
            step = hierarchy.step(q)
            if adopt is not None:
                adopt(step.kinematics)
        clear = sim.min_clearance()
        min_clear = torch.minimum(min_clear, clear)
        hit = (clear < 0) & ~collided
        collision_step[hit] = t
        collided |= hit
        stopped |= hit
    final_ee = robot.kinematics(q).ee_position().to(dev)
    return RolloutBatch(qs, ees, qdots, torch.stack(log, 1), q.clone(), final_ee, collided, collision_step,
                        min_clear, slack, nan_step)
