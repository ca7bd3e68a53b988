"""Global reaching policies: one policy for a whole region of targets (``exp.kind: reach_global``).

The paper's RBF policies are local: one target, one policy. Here the policy
is conditioned on the task context, the target, given in the policy's own state
coordinates (plane coordinates for ``reach2d_global``, world coordinates for
``reach3d_global``): ė* = π([x, c]). It is trained with ``GradientLearner``
over targets drawn uniformly from ``exp.targets`` (``exp.episodes`` fresh
targets per gradient step, each one roll-out), and judged on ``exp.heldout``
targets drawn once from the same region with their own seed and never used
for training (training targets are fresh continuous draws, so none coincides
with a held-out one).

The safety levels are those of the fixed-target experiment the config
extends (joint limits, arm–plate clearance, projection): whatever the policy
outputs, they hold.

Outputs: the run directory of ``ReachRunner`` plus, per trial,
``heldout.npz`` (targets, final distances, collided flags of the final
held-out roll-outs) and in ``summary.json``: ``heldout_success_rate`` (final
distance below ``exp.converge_tol``, over all trials' held-out roll-outs),
``heldout_collisions`` (held-out roll-outs that touched the plate, all
evaluations), ``training_collisions`` (training roll-outs that did) and per trial
the held-out curve.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from ..errors import ConfigError, InputError
from ..learners.gradient import GradientLearner
from ..policies import ContextMLPPolicy
from ..runs.outputs import write_summary
from ..runs.runner import TrialRunner
from .reach import ReachSetup
from .reward import reach_rewards, returns
from .rollout import ModuleCommand, rollout


def plane_frame(setup: ReachSetup) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(origin, u, v) of a 2-D reach setup's plane coordinates (``build_reach`` keeps them)."""
    if setup.plane_frame is None:
        raise InputError("plane_frame: the setup has no plane (exp.projection is false)")
    return setup.plane_frame


class GlobalReachRunner(TrialRunner):
    """Trains context-conditioned policies over random targets; evaluates on held-out targets.

    Its own protocol (``run``) replaces the runner's: M random targets per step,
    evaluations on held-out ones. It keeps its trials in one process and has no
    checkpoints yet.
    """

    shardable = False

    def __init__(self, cfg, out_dir, writer_factory=None, **kwargs):
        if cfg.learner.name != "gradient":
            raise ConfigError(f"exp.kind 'reach_global' is learned with learner=gradient, "
                              f"got learner={cfg.learner.name!r}")
        if cfg.policy.name != "mlp":
            raise ConfigError(f"exp.kind 'reach_global' needs a context-conditioned policy: policy=mlp, "
                              f"got {cfg.policy.name!r}")
        super().__init__(cfg, out_dir, writer_factory, checkpoint=False, **kwargs)
        exp = self.exp
        d = self.setup.out_dim
        self.t_lower = torch.as_tensor(list(exp.targets.lower), dtype=torch.float64)
        self.t_upper = torch.as_tensor(list(exp.targets.upper), dtype=torch.float64)
        if self.t_lower.numel() != d or self.t_upper.numel() != d:
            raise InputError(f"exp.targets.lower/upper must have {d} numbers (the policy state), "
                             f"got {list(exp.targets.lower)}, {list(exp.targets.upper)}")
        if self.setup.plane is not None:
            o, u, v = plane_frame(self.setup)
            self._to_world = lambda c: o + c[:, :1] * u + c[:, 1:2] * v
            probe = torch.stack([self.t_lower, self.t_upper])
            if not torch.allclose(self.setup.to_state(self._to_world(probe)), probe, atol=1e-9):
                raise RuntimeError("plane_frame disagrees with build_reach's plane coordinates")
        else:
            self._to_world = lambda c: c
        g = torch.Generator().manual_seed(int(exp.heldout_seed))
        self.heldout = self._draw(int(exp.heldout), g)
        self.generators = {t.index: torch.Generator().manual_seed(10_000 + t.seed) for t in self.trials}
        self.heldout_curves = {t.index: [] for t in self.trials}
        self.heldout_final = {}
        self.heldout_collisions = 0
        self.training_collisions = 0

    def _draw(self, k: int, gen) -> torch.Tensor:
        r = torch.rand(k, self.t_lower.numel(), dtype=torch.float64, generator=gen)
        return self.t_lower + r * (self.t_upper - self.t_lower)

    def make_policy(self, seed: int):
        cp, pc = self.cfg.policy, self.exp.get("context_policy", {})
        lo, hi = self.setup.state_lower, self.setup.state_upper
        d = self.setup.out_dim
        # Input [x, c]: the state and the target, both normalised by the search box (+ c − x).
        return ContextMLPPolicy(d, d, d, hidden=tuple(cp.hidden), activation=cp.activation,
                                output_scale=float(pc.get("output_scale", cp.output_scale)),
                                relative=bool(pc.get("relative", True)), bounded=bool(pc.get("bounded", True)),
                                state_shift=(lo + hi) / 2, state_scale=(hi - lo) / 2, init_seed=seed)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, trials) -> dict:
        """Noise-free roll-outs of every trial's policy on every held-out target (no gradients)."""
        H = self.heldout.shape[0]
        ctx = self.heldout.repeat(len(trials), 1)
        with torch.no_grad():
            batch = rollout(self.setup, self.sim, ModuleCommand([t.policy for t in trials], H, ctx), self.steps,
                            batch=len(trials) * H, differentiable=True)
        targets = self._to_world(ctx)
        d = (batch.final_ee - targets).norm(dim=1)
        out = {}
        for i, t in enumerate(trials):
            sl = slice(i * H, (i + 1) * H)
            out[t.index] = (d[sl].numpy(), batch.collided[sl].numpy(), batch.min_clearance[sl].numpy(), batch.q[sl])
            t.min_clearance = min(t.min_clearance, float(batch.min_clearance[sl].min()))
            self.heldout_collisions += int(batch.collided[sl].sum())
        return out

    # ------------------------------------------------------------------ protocol
    def run(self, progress=None, resume: bool = False) -> dict:
        if resume:
            raise ConfigError("resume is not supported for exp.kind=reach_global (no checkpoints yet): start a new run")
        start = time.perf_counter()
        exp, rw = self.exp, self.exp.reward
        M, updates, every = int(exp.episodes), int(exp.updates), int(exp.get("eval_every", 25))
        tol = float(exp.converge_tol)
        target_rate = float(exp.get("heldout_success_target", 0.9))
        writers = {t.index: self.writer_factory(t.index) for t in self.trials} if self.writer_factory else {}

        def log_eval(trials):
            for idx, (d, _col, _, _) in self.evaluate(trials).items():
                t = self.trials[idx]
                rate = float((d < tol).mean())
                self.heldout_curves[idx].append((t.learner.n_rollouts, rate, float(np.median(d))))
                if rate >= target_rate and not t.converged:
                    t.converged, t.rollouts_to_converge = True, t.learner.n_rollouts
                if idx in writers:
                    writers[idx].add_scalar("heldout/success_rate", rate, t.learner.n_rollouts)
                    writers[idx].add_scalar("heldout/median_distance", float(np.median(d)), t.learner.n_rollouts)

        for k in range(updates):
            live = [t for t in self.trials if not t.done]
            if not live:
                break
            ctx = torch.cat([self._draw(M, self.generators[t.index]) for t in live])
            batch = rollout(self.setup, self.sim, ModuleCommand([t.policy for t in live], M, ctx), self.steps,
                            batch=len(live) * M, differentiable=True)
            self.max_replay_error = max(self.max_replay_error, batch.replay_error)
            d = (batch.final_ee - self._to_world(ctx)).norm(dim=1)
            R = returns(reach_rewards(batch.qdot, d, float(rw.alpha1), float(rw.alpha2)), rw.returns)[1]
            # Each trial's loss is the mean over its own M episodes; the parameters are disjoint.
            torch.stack([t.learner.loss(R[i * M:(i + 1) * M]).mean() for i, t in enumerate(live)]).sum().backward()
            d, R = d.detach(), R.detach()
            for i, t in enumerate(live):
                sl = slice(i * M, (i + 1) * M)
                col = batch.collided[sl]
                self.training_collisions += int(col.sum())
                t.min_clearance = min(t.min_clearance, float(batch.min_clearance[sl].min()))
                t.safety_slack = max(t.safety_slack, float(batch.safety_slack[sl].max()))
                for j in range(sl.start, sl.stop):
                    t.q.append(batch.q[j].float().numpy())
                    t.ee.append(batch.ee[j].float().numpy())
                    t.returns.append(float(R[j]))
                    t.collided_flags.append(bool(batch.collided[j]))
                t.final_distance = float(d[sl].mean())
                if not isinstance(t.learner, GradientLearner):   # __init__ asks for learner=gradient
                    raise ConfigError(f"exp.kind 'reach_global' steps a GradientLearner, trial {t.index} has a "
                                      f"{type(t.learner).__name__}")
                t.learner.step(None, episodes=M, update=not col.any())
                if t.index in writers:
                    w = writers[t.index]
                    w.add_scalar("rollout/return", float(R[sl].mean()), t.learner.n_rollouts)
                    w.add_scalar("rollout/final_distance", float(d[sl].mean()), t.learner.n_rollouts)
                if progress is not None:
                    progress.update(M)
                if col.any():   # the protocol: a trial ends at its first collision
                    t.collided, t.done = True, True
            if (k + 1) % every == 0 and k + 1 < updates:
                log_eval([t for t in self.trials if not t.done])
        final = self.evaluate(self.trials)
        for idx, (d, col, clear, q) in final.items():
            t = self.trials[idx]
            rate = float((d < tol).mean())
            self.heldout_curves[idx].append((t.learner.n_rollouts, rate, float(np.median(d))))
            if rate >= target_rate and not t.converged:
                t.converged, t.rollouts_to_converge = True, t.learner.n_rollouts
            t.eval_q = [q[j].float().numpy() for j in range(q.shape[0])]
            t.eval_distance = [float(x) for x in d]
            t.eval_returns = [(t.learner.n_rollouts, float("nan"))] * q.shape[0]
            t.final_distance = float(np.median(d))
            self.heldout_final[idx] = (d, col, clear)
        for w in writers.values():
            w.close()
        return self._finish(time.perf_counter() - start)

    def _finish(self, wall: float) -> dict:
        summary = super()._finish(wall)
        tol = float(self.exp.converge_tol)
        all_d = np.concatenate([self.heldout_final[t.index][0] for t in self.trials])
        for entry, t in zip(summary["trials"], self.trials, strict=True):
            d, col, clear = self.heldout_final[t.index]
            entry.update({"heldout_success_rate": float((d < tol).mean()),
                          "heldout_median_distance": float(np.median(d)),
                          "heldout_max_distance": float(d.max()),
                          "heldout_collisions": int(col.sum()),
                          "heldout_curve": self.heldout_curves[t.index]})
            np.savez_compressed(self.out_dir / f"trial_{t.index:02d}" / "heldout.npz",
                                targets=self.heldout.numpy(), targets_world=self._to_world(self.heldout).numpy(),
                                final_distance=d, collided=col, min_clearance=clear)
        summary.update({
            "heldout_targets": int(self.heldout.shape[0]),
            "heldout_success_rate": float((all_d < tol).mean()),
            "heldout_collisions": self.heldout_collisions,
            "training_collisions": self.training_collisions,
            "training_rollouts": sum(t.learner.n_rollouts for t in self.trials),
            "episodes_per_update": int(self.exp.episodes),
        })
        write_summary(self.out_dir, summary)
        return summary
