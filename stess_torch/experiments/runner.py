"""Run a learning experiment: trials of PoWER roll-outs, convergence checks, logs.

The protocol of DESIGN.md 3: per trial, ``n_initial`` roll-outs around θ = 0,
then one roll-out and one update at a time up to ``rollouts``; after every
update the noise-free policy is rolled out once (logged, not counted) and the
trial has converged when it reaches the goal. A trial ends at its first
collision, at convergence or at the roll-out limit.

All trials advance together: each iteration gathers every live trial's
learning roll-out and evaluation roll-out into one batch (chunks of
``max_batch``) through the batched kinematics, cascade and simulator.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..learners import PoWER
from ..policies import MLPPolicy, RBFPolicy
from ..robot import Robot
from ..sim import make_sim
from .reach import build_reach
from .reward import reach_rewards, returns
from .rollout import rollout


def make_policy(cfg_policy, setup, seed: int = 0):
    """The policy named by ``policy.name`` for a setup's state and output dimensions."""
    name = cfg_policy.name
    if name == "rbf":
        return RBFPolicy(setup.kernel_centers, setup.out_dim, sigma=cfg_policy.get("sigma"),
                         learn_centers=bool(cfg_policy.get("learn_centers", False)),
                         learn_widths=bool(cfg_policy.get("learn_widths", False)))
    if name == "mlp":
        lo, hi = setup.state_lower, setup.state_upper
        return MLPPolicy(setup.kernel_centers.shape[1], setup.out_dim, hidden=tuple(cfg_policy.hidden),
                         activation=cfg_policy.activation, output_scale=float(cfg_policy.output_scale),
                         input_shift=(lo + hi) / 2, input_scale=(hi - lo) / 2, init_seed=seed)
    raise ValueError(f"unknown policy.name {name!r}; choose 'rbf' or 'mlp'")


def make_learner(cfg_learner, exp, policy, seed: int):
    if cfg_learner.name != "power":
        raise ValueError(f"unknown learner.name {cfg_learner.name!r}; available: 'power'")
    return PoWER(policy, gamma=list(exp.gamma) if not isinstance(exp.gamma, (int, float)) else float(exp.gamma),
                 n_initial=int(exp.n_initial), n_best_importance=int(exp.n_best_importance),
                 n_best_beta=int(exp.n_best_beta), seed=seed, weighting=cfg_learner.weighting)


@dataclass
class Trial:
    """One learning trial's state and records."""

    index: int
    seed: int
    policy: object
    learner: PoWER
    done: bool = False
    collided: bool = False
    converged: bool = False
    rollouts_to_converge: int | None = None
    min_clearance: float = float("inf")
    final_distance: float = float("nan")
    evaluated_updates: int = 0
    q: list = field(default_factory=list)
    ee: list = field(default_factory=list)
    returns: list = field(default_factory=list)
    collided_flags: list = field(default_factory=list)
    eval_q: list = field(default_factory=list)
    eval_returns: list = field(default_factory=list)   # (learning roll-outs so far, noise-free return)
    eval_distance: list = field(default_factory=list)
    safety_slack: float = 0.0


class ReachRunner:
    """Runs ``trials`` learning trials of a reaching experiment and writes the run directory."""

    def __init__(self, cfg, out_dir: Path, writer_factory=None):
        torch.set_num_threads(int(cfg.get("torch_threads", 1)))
        self.cfg = cfg
        self.exp = cfg.exp
        self.out_dir = Path(out_dir)
        self.robot = Robot.load(cfg.robot.name)
        self.setup = self.build_setup()
        sim_kw = {k: v for k, v in cfg.sim.items() if k != "name"}
        self.dt = float(sim_kw.get("dt", 0.01))
        self.sim = make_sim(cfg.sim.name, self.robot, self.setup.scene, **sim_kw)
        self.steps = int(round(float(self.exp.horizon_s) / self.dt))
        self.max_batch = int(self.exp.get("max_batch", 64))
        self.trials = []
        for i in range(int(cfg.trials)):
            seed = int(cfg.seed) + i
            policy = make_policy(cfg.policy, self.setup, seed)
            self.trials.append(Trial(i, seed, policy, make_learner(cfg.learner, self.exp, policy, seed)))
        self.template = copy.deepcopy(self.trials[0].policy)
        self.writer_factory = writer_factory

    # ------------------------------------------------- what a kind of experiment defines
    def build_setup(self):
        """The experiment's scene, hierarchy (with a policy slot) and kernel layout."""
        return build_reach(self.exp, self.robot, solver=self.cfg.solver.backend, damping=float(self.cfg.solver.damping))

    def score(self, batch):
        """(d (B,), Q (B,T), R (B,), success (B,) bool) of a batch of roll-outs.

        d is the distance logged as ``final_distance``; success is the
        convergence test of a noise-free roll-out.
        """
        d = (batch.final_ee - self.setup.target).norm(dim=1)
        rw = self.exp.reward
        r = reach_rewards(batch.qdot, d, float(rw.alpha1), float(rw.alpha2))
        Q, R = returns(r, rw.returns)
        return d, Q, R, d < float(self.exp.converge_tol)

    # ------------------------------------------------------------------ roll-outs
    def _run_batch(self, bases, noises):
        """Roll out parameter rows in chunks of max_batch; returns a list of per-row results."""
        out = []
        for s in range(0, len(bases), self.max_batch):
            base = torch.stack(bases[s:s + self.max_batch])
            noise = torch.stack(noises[s:s + self.max_batch])
            batch = rollout(self.setup, self.sim, self.template, base, noise, self.steps)
            out.append(batch)
        return out

    # ------------------------------------------------------------------ protocol
    def run(self, progress=None) -> dict:
        start = time.perf_counter()
        exp = self.exp
        max_rollouts = int(exp.rollouts)
        writers = {t.index: self.writer_factory(t.index) for t in self.trials} if self.writer_factory else {}
        while True:
            live = [t for t in self.trials if not t.done]
            if not live:
                break
            rows = []  # (trial, kind, exploration or None)
            for t in live:
                n_ask = t.learner.n_initial if t.learner.n_rollouts == 0 else 1
                n_ask = min(n_ask, max_rollouts - t.learner.n_rollouts)
                if t.learner.n_updates > t.evaluated_updates:  # θ changed since its last evaluation
                    rows.append((t, "eval", None))
                rows += [(t, "learn", t.learner.ask()) for _ in range(n_ask)]
            bases = [t.learner.theta if kind == "eval" else e.base for t, kind, e in rows]
            noises = [torch.zeros_like(b) if kind == "eval" else e.noise for (t, kind, e), b in zip(rows, bases)]
            results = []
            for batch in self._run_batch(bases, noises):
                d, Q, R, ok = self.score(batch)
                for b in range(batch.q.shape[0]):
                    results.append((batch, b, d[b].item(), Q[b], R[b].item(), bool(ok[b])))
            # Evaluation first: a converged trial does not count the learning roll-out drawn beside it.
            for (t, kind, e), (batch, b, d, Q, R, ok) in zip(rows, results):
                t.min_clearance = min(t.min_clearance, batch.min_clearance[b].item())
                t.safety_slack = max(t.safety_slack, batch.safety_slack[b].item())
                if kind != "eval":
                    continue
                t.evaluated_updates = t.learner.n_updates
                t.eval_q.append(batch.q[b].float().numpy())
                t.eval_returns.append((t.learner.n_rollouts, R))
                t.eval_distance.append(d)
                t.final_distance = d
                if t.index in writers:
                    writers[t.index].add_scalar("eval/return", R, t.learner.n_rollouts)
                    writers[t.index].add_scalar("eval/final_distance", d, t.learner.n_rollouts)
                if batch.collided[b]:
                    t.collided, t.done = True, True
                elif ok:
                    t.converged, t.done = True, True
                    t.rollouts_to_converge = t.learner.n_rollouts
            for (t, kind, e), (batch, b, d, Q, R, ok) in zip(rows, results):
                if kind != "learn" or t.done:
                    continue
                t.learner.tell(e, returns_to_go=Q, episode_return=R, most_active=batch.active[b])
                t.q.append(batch.q[b].float().numpy())
                t.ee.append(batch.ee[b].float().numpy())
                t.returns.append(R)
                t.collided_flags.append(bool(batch.collided[b]))
                if t.index in writers:
                    w = writers[t.index]
                    n = t.learner.n_rollouts
                    w.add_scalar("rollout/return", R, n)
                    w.add_scalar("rollout/final_distance", d, n)
                    w.add_scalar("rollout/min_clearance", batch.min_clearance[b].item(), n)
                    w.add_scalar("learner/beta", t.learner.beta, n)
                if progress is not None:
                    progress.update(1)
                if batch.collided[b]:
                    t.collided, t.done = True, True
                    t.final_distance = d
                elif t.learner.n_rollouts >= max_rollouts:
                    t.done = True
                    if not t.eval_distance:
                        t.final_distance = d
        for w in writers.values():
            w.close()
        return self._finish(time.perf_counter() - start)

    # ------------------------------------------------------------------ outputs
    def _finish(self, wall: float) -> dict:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.setup.scene.to_json(self.out_dir / "scene.json", self.robot)
        trials = []
        for t in self.trials:
            d = self.out_dir / f"trial_{t.index:02d}"
            d.mkdir(exist_ok=True)
            T, n = self.steps, self.robot.n_dof
            np.savez_compressed(
                d / "rollouts.npz",
                q=np.stack(t.q) if t.q else np.zeros((0, T, n), np.float32),
                ee=np.stack(t.ee) if t.ee else np.zeros((0, T, 3), np.float32),
                R=np.asarray(t.returns, dtype=np.float64),
                collided=np.asarray(t.collided_flags, dtype=bool),
                eval_q=np.stack(t.eval_q) if t.eval_q else np.zeros((0, T, n), np.float32),
                eval_R=np.asarray([r for _, r in t.eval_returns], dtype=np.float64),
                eval_after=np.asarray([k for k, _ in t.eval_returns], dtype=np.int64),
                eval_distance=np.asarray(t.eval_distance, dtype=np.float64),
                outcome=np.asarray("collision" if t.collided else "converged" if t.converged else "limit"),
            )
            torch.save({"policy": t.policy.state_dict(), "theta": t.learner.theta,
                        "policy_cfg": dict(self.cfg.policy), "exp": self.exp.name}, d / "policy.pt")
            trials.append({"seed": t.seed, "collided": t.collided, "converged": t.converged,
                           "rollouts": t.learner.n_rollouts, "rollouts_to_converge": t.rollouts_to_converge,
                           "min_clearance": t.min_clearance, "final_distance": t.final_distance,
                           "max_safety_slack": t.safety_slack})
        conv = [t["rollouts_to_converge"] for t in trials if t["converged"]]
        summary = {
            "exp": self.exp.name, "robot": self.robot.name, "sim": self.cfg.sim.name,
            "policy": self.cfg.policy.name, "learner": self.cfg.learner.name,
            "kernel_counts": list(self.setup.kernel_counts), "horizon_steps": self.steps,
            "trials": trials,
            "collision_trials": sum(t["collided"] for t in trials),
            "converged_trials": len(conv),
            "mean_rollouts_to_converge": float(np.mean(conv)) if conv else None,
            "wall_time_s": wall,
        }
        (self.out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        return summary

    def close(self):
        self.sim.close()


def runner_class(cfg):
    """The runner for ``exp.kind`` (reach, grasp) and ``learner.name``."""
    kind = cfg.exp.get("kind")
    if kind == "reach":
        return ReachRunner
    if kind == "grasp":
        from .grasp import GraspRunner
        return GraspRunner
    raise ValueError(f"exp.kind {kind!r} has no runner; available: 'reach', 'grasp'")


def run_experiment(cfg, out_dir: Path) -> dict:
    """Run ``cfg``'s experiment into ``out_dir`` with a progress bar and TensorBoard per trial."""
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    out_dir = Path(out_dir)
    runner = runner_class(cfg)(cfg, out_dir, writer_factory=lambda i: SummaryWriter(str(out_dir / "tb" / f"trial_{i:02d}")))
    try:
        with tqdm(total=int(cfg.trials) * int(cfg.exp.rollouts), desc=cfg.exp.name, unit="roll-out",
                  disable=not cfg.progress) as bar:
            return runner.run(progress=bar)
    finally:
        runner.close()
