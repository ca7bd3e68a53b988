"""The trial runner: every learner's trials, in lockstep batches, with checkpoints and logs.

The protocol (docs/protocol.md, "Protocol"): per trial, the learner proposes
roll-outs (PoWER: ``n_initial`` around θ = 0, then one at a time) up to
``exp.rollouts``; after every update the noise-free policy is rolled out once
(logged, not counted) and the trial has converged when it reaches the goal. A
trial ends at its first collision, at convergence or at the roll-out limit.

All live trials advance together: each iteration gathers every trial's
proposals and evaluation roll-outs into one batch (chunks of ``max_batch``)
through the batched kinematics, cascade and simulator. A differentiable
learner (``learner=gradient``) is rolled out with gradients in a
differentiable ``KinematicSim``, and the batch's losses are back-propagated
once before the learners step (``learners/base.py``).

With an output directory the runner checkpoints after every iteration
(``checkpoint.py``) and ``run(resume=True)`` continues from the last
checkpoint: the finished run directory equals that of an uninterrupted run.
Setup mistakes raise :class:`ConfigError` naming the config key, link or
obstacle. A runner may hold only some of the trials (``trial_indices``):
``parallel.py`` runs the shards of a ``workers=N`` run so, one per process.

What it runs comes from the experiment's kind (``kinds.py``): the setup
builder and the score registered for ``exp.kind`` (the reach experiments when
none is set), or a :class:`~stess_torch.runs.kinds.ExperimentKind` passed in.
A kind whose protocol needs more subclasses :class:`TrialRunner` and
overrides hooks only: ``after_rollout``, ``make_policy``, ``extra_state``,
``solver_spec``, ``run``.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import torch

from ..errors import ConfigError, config_context
from ..experiments.rollout import ExploringCommand, ModuleCommand, RolloutBatch, rollout  # kind-agnostic
from ..learners.base import Outcome, Proposal
from ..policies import Policy
from ..robot import Robot
from ..sim import KinematicSim, Simulator, make_sim
from . import checks
from .checkpoint import Checkpointer
from .devices import resolve_device, tensors_to
from .factories import make_learner, make_policy, make_robot, use_config_kinematics
from .kinds import DEFAULT_KIND, ExperimentKind, experiment_kind
from .outputs import (
    check_same_config,
    container,
    read_summary,
    summarize,
    tensorboard_writers,
    trial_entry,
    write_summary,
    write_trial,
)
from .report import write_report
from .trial import Trial

__all__ = ["TrialRunner", "ReachRunner"]

_EVAL, _LEARN = "eval", "learn"


class TrialRunner:
    """Runs ``trials`` learning trials of an experiment and writes the run directory.

    ``trial_indices``: run only these of the config's trials (trial i still uses
    seed + i), as one shard of a run split over processes.
    ``kind``: the experiment's setup builder and score; by default those registered
    for ``exp.kind`` (``kinds.py``; the reach experiments when the config names none).
    ``writer_factory``: ``f(trial_index, purge_step=None)`` -> a TensorBoard-like writer; by
    default TensorBoard in ``out_dir/tb/trial_XX`` (``False``: none).

    ``run()`` writes the whole run directory that ``run_experiment`` writes (summary.json, scene.json,
    trial_XX/, tb/, config.yaml, returns.png); a runner over some of the trials only (a shard)
    leaves config.yaml and returns.png to the run it is part of.
    """

    shardable = True   # its trials may run in separate processes (parallel.py)

    def __init__(self, cfg, out_dir: Path, writer_factory=None, checkpoint: bool | None = None,
                 trial_indices=None, kind: ExperimentKind | None = None) -> None:
        torch.set_num_threads(int(cfg.get("torch_threads", 1)))
        self.cfg = cfg
        self.exp = cfg.exp
        self.out_dir = Path(out_dir)
        self.device = resolve_device(cfg.get("device", "cpu"))
        checks.check_counts(cfg)
        self.kind = kind if kind is not None else experiment_kind(self.exp.get("kind", DEFAULT_KIND))
        with config_context(f"robot.name={cfg.robot.name!r}"):
            self.robot = self.load_robot()
        use_config_kinematics(self.robot, cfg.robot)
        self.check_solver()
        with config_context(f"exp={self.exp.name!r}"):
            self.setup = self.build_setup()
        indices = range(int(cfg.trials)) if trial_indices is None else [int(i) for i in trial_indices]
        if not indices or not all(0 <= i < int(cfg.trials) for i in indices):
            raise ConfigError(f"trial indices {list(indices)} are not among the {cfg.trials} trials of the config")
        self.trials = []   # policies and learners live on the CPU: PoWER's arithmetic is tiny
        for i in indices:
            seed = int(cfg.seed) + i
            with config_context(f"policy={cfg.policy.name!r}"):
                policy = self.make_policy(seed)
            with config_context(f"learner={cfg.learner.name!r}"):
                learner = make_learner(cfg.learner, self.exp, policy, seed, cfg.policy)
            self.trials.append(Trial(i, seed, policy, learner))
        self.differentiable = self.trials[0].learner.differentiable
        self.template = copy.deepcopy(self.trials[0].policy)   # evaluates every roll-out's θ
        if self.device.type != "cpu":   # built on the CPU, then carried over whole
            self.setup = tensors_to(self.setup, self.device)
            self.robot = self.setup.robot
            self.template = self.template.to(self.device)
        sim_kw = {k: v for k, v in cfg.sim.items() if k != "name"}
        self.dt = float(sim_kw.get("dt", 0.01))
        with config_context(f"sim={cfg.sim.name!r}"):
            self.sim = self.make_sim(sim_kw)
        self.steps = int(round(float(self.exp.horizon_s) / self.dt))
        self.max_batch = int(self.exp.get("max_batch", 64))
        self.per_iteration = int(cfg.get("rollouts_per_iteration", 1))
        try:
            if self.steps < 1:
                raise ConfigError(f"exp.horizon_s={self.exp.horizon_s} is shorter than one control period "
                                  f"sim.dt={self.dt}")
            self.check_start()
        except BaseException:
            self.sim.close()
            raise
        self.writer_factory = tensorboard_writers(self.out_dir) if writer_factory is None else writer_factory or None
        self.whole_run = trial_indices is None   # holds every trial: writes the run's report files
        self.reported = False                    # config.yaml and returns.png written by run()
        self.checkpointer = Checkpointer(self.out_dir) if (checkpoint if checkpoint is not None
                                                           else cfg.get("checkpoint", True)) else None
        self.iteration = 0            # completed lockstep iterations
        self._wall_before = 0.0       # wall time of earlier sessions of a resumed run
        self.max_replay_error = 0.0   # differentiable roll-outs: how far the cascade's torch replay strayed
        # Called as f(runner, rows, results) after every lockstep iteration (the live viewer); results[i] is
        # (batch, b, d, Q, R, ok) of rows[i] = (trial, "eval" | "learn", proposal). They must not change them.
        self.observers: list = []

    # ------------------------------------------------- what a kind of experiment defines
    def load_robot(self) -> Robot:
        """``robot.name`` on the CPU (the setup is built there and moved to ``device`` after)."""
        return make_robot(self.cfg.robot)

    def make_sim(self, sim_kw: dict) -> Simulator:
        """The configured simulator; a differentiable learner always gets a differentiable KinematicSim
        (PyBullet has no gradients; on the YuMi arm its collision geometry is the same spheres)."""
        if self.differentiable:
            return KinematicSim(self.robot, self.setup.scene, dt=self.dt, differentiable=True)
        return make_sim(self.cfg.sim.name, self.robot, self.setup.scene, **sim_kw)

    def make_policy(self, seed: int) -> Policy:
        return make_policy(self.cfg.policy, self.setup, seed)

    def check_start(self) -> None:
        """Refuse a scene whose obstacles already overlap the arm at the start configuration."""
        checks.check_start(self.setup, self.sim, self.robot)

    @property
    def solver_spec(self) -> dict:
        """The ``solver`` config minus ``damping``: the backend and its options (conf/solver/)."""
        return checks.solver_spec(self.cfg.solver)

    def check_solver(self) -> None:
        """Build the configured cascade solver once, so that a bad option is named before any roll-out."""
        checks.check_solver(self.solver_spec, float(self.cfg.solver.damping))

    def extra_state(self) -> dict:
        """A subclass's own state to checkpoint beside the trials (see ``load_extra_state``)."""
        return {"max_replay_error": self.max_replay_error}

    def load_extra_state(self, state: dict) -> None:
        """Restore what ``extra_state`` returned."""
        self.max_replay_error = float(state.get("max_replay_error", 0.0))

    def build_setup(self):
        """The experiment's scene, hierarchy (with a policy slot) and kernel layout: the kind's builder."""
        return self.kind.build(self.exp, self.robot, solver=self.solver_spec, damping=float(self.cfg.solver.damping))

    def score(self, batch: RolloutBatch) -> tuple[torch.Tensor, ...]:
        """(d (B,), Q (B,T), R (B,), success (B,) bool) of a batch of roll-outs: the kind's score.

        d is the distance logged as ``final_distance``; success is the
        convergence test of a noise-free roll-out. Differentiable in the batch.
        """
        return self.kind.score(self.setup, self.exp, batch)

    def after_rollout(self, batch: RolloutBatch) -> RolloutBatch:
        """Hook run on each chunk while the simulator still holds its final state (grasp: close and lift)."""
        return batch

    # ------------------------------------------------------------------ roll-outs
    def _run_rows(self, rows) -> list:
        """Roll out (trial, kind, proposal) rows in chunks of max_batch; one (batch, b, d, Q, R, ok) per row."""
        out = []
        for s in range(0, len(rows), self.max_batch):
            chunk = rows[s:s + self.max_batch]
            if self.differentiable:
                # Each trial's policy module on its own row: the gradient reaches its parameters.
                batch = rollout(self.setup, self.sim, ModuleCommand([t.policy for t, _, _ in chunk]), self.steps,
                                batch=len(chunk), differentiable=True)
                self.max_replay_error = max(self.max_replay_error, batch.replay_error)
            else:
                base = torch.stack([p.base for _, _, p in chunk]).to(self.device)
                noise = torch.stack([torch.zeros_like(p.base) if p.noise is None else p.noise
                                     for _, _, p in chunk]).to(self.device)
                batch = rollout(self.setup, self.sim, ExploringCommand(self.template, base, noise), self.steps)
            batch = self.after_rollout(batch)
            d, Q, R, ok = self.score(batch)
            if self.differentiable:   # trials' parameters are disjoint: one backward pass for all
                torch.stack([t.learner.loss(R[b]) for b, (t, _, _) in enumerate(chunk)]).sum().backward()
            d, Q, R, ok = (v.detach().cpu() for v in (d, Q, R, ok))
            if self.device.type != "cpu" or self.differentiable:
                batch = batch.detached_cpu()
            out += [(batch, b, d[b].item(), Q[b], R[b].item(), bool(ok[b])) for b in range(len(chunk))]
        return out

    # ------------------------------------------------------------------ protocol
    def run(self, progress=None, resume: bool = False) -> dict:
        """Run (or, with ``resume``, continue from the checkpoint in out_dir) every trial to its end."""
        start = time.perf_counter()
        purge = {}
        if resume:
            if self.checkpointer is None:
                raise ConfigError("resume needs checkpointing on (checkpoint=true)")
            state = self.checkpointer.load(self.trials)
            check_same_config(state["config"], self.cfg)
            if state.get("finished"):
                return read_summary(self.out_dir)
            self.iteration, self._wall_before = int(state["iteration"]), float(state["wall_time_s"])
            self.load_extra_state(state["extra"])
            # TensorBoard hides what the killed session logged after its last checkpoint.
            purge = {t.index: t.learner.n_rollouts + 1 for t in self.trials}
            if progress is not None:
                progress.update(sum(t.learner.n_rollouts for t in self.trials))
        writers = {}
        if self.writer_factory:
            writers = {t.index: self.writer_factory(t.index, purge_step=purge[t.index]) if purge
                       else self.writer_factory(t.index) for t in self.trials}
        try:
            while True:
                live = [t for t in self.trials if not t.done]
                if not live:
                    break
                self._iterate(live, int(self.exp.rollouts), writers, progress)
                self.iteration += 1
                if self.checkpointer is not None:
                    self.checkpointer.save(self.iteration, self.trials, container(self.cfg), self.extra_state(),
                                           self._wall_before + time.perf_counter() - start)
        finally:
            for w in writers.values():
                w.close()
        wall = self._wall_before + time.perf_counter() - start
        summary = self._finish(wall)
        if self.checkpointer is not None:
            self.checkpointer.save(self.iteration, self.trials, container(self.cfg), self.extra_state(), wall,
                                   finished=True)
            self.checkpointer.remove_logs()
        if self.whole_run:
            write_report(self.cfg, self.out_dir)
            self.reported = True
        return summary

    def _iterate(self, live, max_rollouts: int, writers: dict, progress) -> None:
        """One lockstep iteration: every live trial's evaluation and learning roll-outs, in one batch."""
        rows = []  # (trial, kind, proposal)
        for t in live:
            n = min(t.learner.n_proposals(self.per_iteration), max_rollouts - t.learner.n_rollouts)
            proposals = t.learner.propose(n) if n > 0 else []
            if not proposals:
                raise RuntimeError(f"trial {t.index}: learner {t.learner.name!r} proposed no roll-out with "
                                   f"{t.learner.n_rollouts} of {max_rollouts} done")
            if t.learner.n_updates > t.evaluated_updates and not any(p.evaluates for p in proposals):
                rows.append((t, _EVAL, Proposal(t.learner.theta, evaluates=True)))   # θ changed since its last one
            rows += [(t, _LEARN, p) for p in proposals]
        results = self._run_rows(rows)
        for (t, _, _), (batch, b, *_r) in zip(rows, results, strict=True):
            t.min_clearance = min(t.min_clearance, batch.min_clearance[b].item())
            t.safety_slack = max(t.safety_slack, batch.safety_slack[b].item())
        # Evaluation first: a converged trial does not count the learning roll-out drawn beside it.
        for (t, kind, _), (batch, b, d, _Q, R, ok) in zip(rows, results, strict=True):
            if kind == _EVAL:
                t.note_nan(batch.nan_step, b)
                t.evaluated_updates = t.learner.n_updates
                self._record_eval(t, batch, b, d, R, ok, writers)
        for (t, kind, p), (batch, b, d, Q, R, ok) in zip(rows, results, strict=True):
            if kind != _LEARN or t.done:
                continue
            t.note_nan(batch.nan_step, b)
            t.note_self_contacts(batch.self_contacts, b)
            collided = bool(batch.collided[b])
            last = collided or (p.evaluates and ok) or t.learner.n_rollouts + 1 >= max_rollouts
            t.learner.update(p, Outcome(Q, R, batch.active[b], d, ok, collided, last))
            t.q.append(batch.q[b].float().numpy())
            t.ee.append(batch.ee[b].float().numpy())
            t.returns.append(R)
            t.collided_flags.append(collided)
            if p.evaluates:   # noise free at θ: also the evaluation, counted with this roll-out
                t.evaluated_updates = t.learner.n_updates
                self._record_eval(t, batch, b, d, R, ok, writers)
            if t.index in writers:
                w, n = writers[t.index], t.learner.n_rollouts
                w.add_scalar("rollout/return", R, n)
                w.add_scalar("rollout/final_distance", d, n)
                w.add_scalar("rollout/min_clearance", batch.min_clearance[b].item(), n)
                for key, value in t.learner.scalars().items():
                    w.add_scalar(f"learner/{key}", value, n)
            if progress is not None:
                progress.update(1)
            if collided:
                t.collided, t.done = True, True
                t.final_distance = d
            elif t.done:
                pass   # converged in _record_eval
            elif t.learner.n_rollouts >= max_rollouts:
                t.done = True
                if not t.eval_distance:
                    t.final_distance = d
        for observe in self.observers:
            observe(self, rows, results)

    def _record_eval(self, t: Trial, batch, b: int, d: float, R: float, ok: bool, writers: dict) -> None:
        """A noise-free roll-out of θ: logged, and the convergence test."""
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

    # ------------------------------------------------------------------ outputs
    def _finish(self, wall: float) -> dict:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.setup.scene.to_json(self.out_dir / "scene.json", self.robot)
        policy_cfg = container(self.cfg.policy)
        for t in self.trials:
            write_trial(self.out_dir, t, self.steps, self.robot.n_dof, policy_cfg, self.exp.name)
        summary = summarize({"exp": self.exp.name, "robot": self.robot.name, "sim": self.sim.name,
                             "policy": self.cfg.policy.name, "learner": self.cfg.learner.name,
                             "kernel_counts": list(self.setup.kernel_counts), "horizon_steps": self.steps},
                            [trial_entry(t) for t in self.trials], wall)
        if self.differentiable:   # trained in KinematicSim: say so, and how close the replay stayed
            summary.update({"rollouts_counted_as": "simulated episodes", "max_replay_error": self.max_replay_error})
        write_summary(self.out_dir, summary)
        return summary

    def close(self) -> None:
        self.sim.close()


ReachRunner = TrialRunner   # the reach experiments (Exp 1-3) are the kind it runs by default
