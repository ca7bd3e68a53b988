"""Reaching experiments learned by back-propagating the return (``learner=gradient``).

A differentiable roll-out runs the reach hierarchy with ``differentiable=True``
(the cascade's gradients, hierarchy/differentiable.py) inside a differentiable
``KinematicSim``, so the episodic return of eq. 8 is a function of the policy's
parameters with an exact gradient. Training roll-outs are always simulated by
``KinematicSim`` (PyBullet has no gradients); on the YuMi arm its collision
geometry is the same spheres that PyBullet checks.

Protocol for a fixed target (Exp 1-3): roll-out k runs the current, noise-free
θ_k (there is no exploration noise), so it is also the convergence check:
when its final distance is below ``exp.converge_tol`` the trial has converged
after k roll-outs (that one included); otherwise one optimizer step follows.
A trial ends at its first collision, at convergence or at ``exp.rollouts``.
All live trials advance together in one batched roll-out (one row per trial).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from ..errors import InputError
from ..learners.gradient import GradientLearner
from ..robot import Robot
from ..sim.kinematic import KinematicSim
from .reach import build_reach
from .runner import ReachRunner, Trial, make_policy, write_summary


@dataclass
class DiffRollout:
    """A differentiable batch of roll-outs: ``qdot`` and ``final_ee`` carry the graph."""

    q: torch.Tensor               # (B,T,n) detached, start of each step
    ee: torch.Tensor              # (B,T,3) detached
    qdot: torch.Tensor            # (B,T,n) with graph
    final_ee: torch.Tensor        # (B,3) with graph
    final_q: torch.Tensor         # (B,n) detached
    collided: torch.Tensor        # (B,) bool
    min_clearance: torch.Tensor   # (B,)
    safety_slack: torch.Tensor    # (B,) largest slack of a safety level
    replay_error: float           # largest |q̇ replay − numeric| seen (hierarchy/differentiable.py)


def differentiable_rollout(setup, sim: KinematicSim, act, steps: int, q0: torch.Tensor | None = None,
                           B: int | None = None) -> DiffRollout:
    """Roll out ``act`` (x (B,d) -> ė* (B,D), a differentiable callable) for ``steps`` control steps.

    q0 (B,n) defaults to ``setup.q0`` repeated B times. An element that collides
    stops there (q̇ = 0 from the next step on), as in ``rollout``.
    """
    if not sim.differentiable:
        raise InputError("differentiable_rollout needs KinematicSim(..., differentiable=True)")
    robot, h = setup.robot, setup.hierarchy
    n = robot.n_dof
    if q0 is None:
        if B is None:
            raise InputError("differentiable_rollout: give q0 (B,n) or B")
        q0 = setup.q0.expand(B, n).clone()
    B = q0.shape[0]
    was = h.differentiable
    h.differentiable = True
    setup.policy_slot.set_policy(act)
    try:
        q = sim.reset(q0)
        qs, ees, qdots = [], [], []
        collided = torch.zeros(B, dtype=torch.bool)
        slack = torch.zeros(B, dtype=torch.float64)
        min_clear = torch.full((B,), float("inf"), dtype=torch.float64)
        err = 0.0

        def clearance(kin):
            # The clearance of q_t from the step's own FK (no second FK pass in the simulator).
            with torch.no_grad():
                per = list(sim.clearances_of(kin.sphere_centers().detach()).values())
            return torch.stack(per).min(0).values if per else torch.full((B,), float("inf"), dtype=torch.float64)

        for _ in range(steps):
            step = h.step(q)
            clear = clearance(step.kinematics)
            min_clear = torch.minimum(min_clear, clear)
            collided = collided | (clear < 0)
            qd = step.qdot
            if collided.any():
                qd = qd * (~collided).to(qd.dtype).unsqueeze(1)
            qs.append(q.detach())
            ees.append(step.kinematics.ee_position().detach())
            qdots.append(qd)
            err = max(err, step.solution.replay_error or 0.0)
            for worst in step.violations.values():
                slack = torch.maximum(slack, worst.detach())
            q = sim.step(qd)
        kin = robot.kinematics(q)
        final_ee = kin.ee_position()
        clear = clearance(kin)
        min_clear = torch.minimum(min_clear, clear)
        collided = collided | (clear < 0)
    finally:
        h.differentiable = was
    return DiffRollout(torch.stack(qs, 1), torch.stack(ees, 1), torch.stack(qdots, 1), final_ee, q.detach(),
                       collided, min_clear, slack, err)


def episodic_return(qdot: torch.Tensor, final_distance: torch.Tensor, alpha1: float, alpha2: float) -> torch.Tensor:
    """Eq. 8's episodic return (reward.returns 'episodic'), differentiable: R = r_T · mean_t r_t.

    qdot (B,T,n), final_distance (B,) -> R (B,). (reward.reach_rewards writes in
    place, which autograd cannot go through.)
    """
    r = torch.exp(-alpha1 * qdot.abs().sum(-1))
    r_T = r[:, -1] * torch.exp(-alpha2 * final_distance ** 2)
    mean = (r[:, :-1].sum(1) + r_T) / r.shape[1]
    return r_T * mean


def objective(R: torch.Tensor, kind: str) -> torch.Tensor:
    """Per-episode loss from returns R (B,): 'return' (−R) or 'log_return' (−log R)."""
    if kind == "return":
        return -R
    if kind == "log_return":
        return -torch.log(R.clamp_min(1e-300))
    raise InputError(f"learner.objective must be 'return' or 'log_return', got {kind!r}")


def make_gradient_learner(cfg_learner, policy, seed: int) -> GradientLearner:
    clip = cfg_learner.get("grad_clip", 1.0)
    return GradientLearner(policy, lr=float(cfg_learner.lr), optimizer=str(cfg_learner.get("optimizer", "adam")),
                           grad_clip=None if clip is None else float(clip),
                           weight_decay=float(cfg_learner.get("weight_decay", 0.0)), seed=seed,
                           lr_decay=float(cfg_learner.get("lr_decay", 1.0)))


def batched_act(policies, rows_per_policy: int = 1, context: torch.Tensor | None = None):
    """A slot callable for several policies at once: rows [i·k, (i+1)·k) go to policies[i].

    With ``context`` (B,c) the policy input is [x, context] (a context-conditioned policy).
    """
    k = int(rows_per_policy)

    def act(x: torch.Tensor) -> torch.Tensor:
        inp = x if context is None else torch.cat([x, context.to(x)], dim=1)
        return torch.cat([p(inp[i * k:(i + 1) * k]) for i, p in enumerate(policies)], dim=0)

    return act


class GradientReachRunner(ReachRunner):
    """``ReachRunner``'s trials and outputs (summary.json, rollouts.npz), learned with ``GradientLearner``."""

    shardable = False   # one process: its trials share one differentiable batch and no checkpoint

    def __init__(self, cfg, out_dir: Path, writer_factory=None):
        torch.set_num_threads(int(cfg.get("torch_threads", 1)))
        self.cfg = cfg
        self.exp = cfg.exp
        self.out_dir = Path(out_dir)
        self.robot = Robot.load(cfg.robot.name)
        self.setup = self.build_setup()
        self.dt = float(cfg.sim.get("dt", 0.01))
        # Gradients need the torch integrator, whatever cfg.sim says (module doc).
        self.sim = KinematicSim(self.robot, self.setup.scene, dt=self.dt, differentiable=True)
        self.steps = round(float(self.exp.horizon_s) / self.dt)
        self.max_batch = int(self.exp.get("max_batch", 64))
        self.objective = str(cfg.learner.get("objective", "return"))
        self.trials = []
        for i in range(int(cfg.trials)):
            seed = int(cfg.seed) + i
            policy = self.make_policy(seed)
            self.trials.append(Trial(i, seed, policy, make_gradient_learner(cfg.learner, policy, seed)))
        self.template = copy.deepcopy(self.trials[0].policy)
        self.writer_factory = writer_factory
        self.max_replay_error = 0.0

    def make_policy(self, seed: int):
        policy = make_policy(self.cfg.policy, self.setup, seed)
        std = float(self.cfg.learner.get("init_std", 0.0))
        if std > 0:
            # Trials that differ from their first roll-out on: the output parameters (θ of an RBF,
            # an MLP's last layer; Policy.output_index() >= 0) start at N(0, init_std²), seeded per trial.
            g = torch.Generator().manual_seed(20_000 + seed)
            theta = policy.get_flat()
            out = policy.output_index() >= 0
            theta[out] += std * torch.randn(int(out.sum()), dtype=theta.dtype, generator=g)
            policy.set_flat(theta)
        return policy

    def build_setup(self):
        return build_reach(self.exp, self.robot, solver=self.solver_spec, damping=float(self.cfg.solver.damping))

    def run(self, progress=None, resume: bool = False) -> dict:
        if resume:
            raise InputError("resume is not supported with learner=gradient (no checkpoints yet): start a new run")
        start = time.perf_counter()
        exp, rw = self.exp, self.exp.reward
        max_rollouts = int(exp.rollouts)
        tol = float(exp.converge_tol)
        writers = {t.index: self.writer_factory(t.index) for t in self.trials} if self.writer_factory else {}
        while True:
            live = [t for t in self.trials if not t.done]
            if not live:
                break
            for s in range(0, len(live), self.max_batch):
                chunk = live[s:s + self.max_batch]
                batch = differentiable_rollout(self.setup, self.sim, batched_act([t.policy for t in chunk]),
                                               self.steps, B=len(chunk))
                self.max_replay_error = max(self.max_replay_error, batch.replay_error)
                d = (batch.final_ee - self.setup.target).norm(dim=1)
                R = episodic_return(batch.qdot, d, float(rw.alpha1), float(rw.alpha2))
                objective(R, self.objective).sum().backward()   # trials' parameters are disjoint
                for b, t in enumerate(chunk):
                    db, Rb = float(d[b].detach()), float(R[b].detach())
                    collided = bool(batch.collided[b])
                    t.min_clearance = min(t.min_clearance, float(batch.min_clearance[b]))
                    t.safety_slack = max(t.safety_slack, float(batch.safety_slack[b]))
                    qb, eeb = batch.q[b].float().numpy(), batch.ee[b].float().numpy()
                    t.q.append(qb), t.ee.append(eeb), t.returns.append(Rb), t.collided_flags.append(collided)
                    # The roll-out is noise free: it is also the evaluation of θ_k.
                    t.eval_q.append(qb), t.eval_returns.append((t.learner.n_rollouts + 1, Rb))
                    t.eval_distance.append(db)
                    t.final_distance = db
                    done = collided or db < tol or t.learner.n_rollouts + 1 >= max_rollouts
                    norm = t.learner.step(None, episodes=1, update=not done)
                    t.evaluated_updates = t.learner.n_updates
                    if t.index in writers:
                        w, n = writers[t.index], t.learner.n_rollouts
                        w.add_scalar("rollout/return", Rb, n)
                        w.add_scalar("rollout/final_distance", db, n)
                        w.add_scalar("rollout/min_clearance", float(batch.min_clearance[b]), n)
                        w.add_scalar("learner/grad_norm", norm, n)
                    if progress is not None:
                        progress.update(1)
                    if collided:
                        t.collided, t.done = True, True
                    elif db < tol:
                        t.converged, t.done = True, True
                        t.rollouts_to_converge = t.learner.n_rollouts
                    elif t.learner.n_rollouts >= max_rollouts:
                        t.done = True
        for w in writers.values():
            w.close()
        summary = self._finish(time.perf_counter() - start)
        return summary

    def _finish(self, wall: float) -> dict:
        summary = super()._finish(wall)
        # The gradient learner trains in KinematicSim; say so, and how close the replay stayed.
        summary.update({"sim": "kinematic", "rollouts_counted_as": "simulated episodes",
                        "max_replay_error": self.max_replay_error})
        write_summary(self.out_dir, summary)
        return summary
