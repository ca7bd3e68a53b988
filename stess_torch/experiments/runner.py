"""Run a learning experiment: trials of PoWER roll-outs, convergence checks, logs.

The protocol of DESIGN.md 3: per trial, ``n_initial`` roll-outs around θ = 0,
then one roll-out and one update at a time up to ``rollouts``; after every
update the noise-free policy is rolled out once (logged, not counted) and the
trial has converged when it reaches the goal. A trial ends at its first
collision, at convergence or at the roll-out limit.

All trials advance together: each iteration gathers every live trial's
learning roll-out and evaluation roll-out into one batch (chunks of
``max_batch``) through the batched kinematics, cascade and simulator.

With an output directory the runner checkpoints after every iteration
(``checkpoint.py``) and ``run(resume=True)`` continues from the last
checkpoint; the finished run directory is the same as that of an uninterrupted
run. Mistakes in the configuration found while setting up raise
:class:`ConfigError` naming the config key, link or obstacle at fault.

A runner may hold only some of the trials (``trial_indices``): ``parallel.py``
runs the shards of a ``workers=N`` run so, one per process.
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..errors import ConfigError, InputError
from ..hierarchy.task_hierarchy import make_solver
from ..learners import PoWER
from ..policies import MLPPolicy, RBFPolicy
from ..robot import Robot
from ..sim import make_sim
from .checkpoint import Checkpointer, atomic_save
from .devices import tensors_to
from .reach import build_reach
from .reward import reach_rewards, returns
from .rollout import rollout


@contextlib.contextmanager
def _config_context(what: str):
    """Turn a ValueError/KeyError raised while building ``what`` into a ConfigError saying so."""
    try:
        yield
    except ConfigError:
        raise
    except (ValueError, KeyError) as e:
        raise ConfigError(f"{what}: {e}") from e


def _resolve_device(name) -> torch.device:
    try:
        device = torch.device(str(name))
    except RuntimeError as e:
        raise ConfigError(f"device={name!r} is not a torch device ({e}); use cpu or cuda") from e
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={name!r} but torch finds no CUDA GPU (torch.cuda.is_available() is False); "
                          "use device=cpu")
    return device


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
    raise InputError(f"unknown policy.name {name!r}; choose 'rbf' or 'mlp'")


def make_learner(cfg_learner, exp, policy, seed: int, cfg_policy=None):
    """PoWER over ``policy`` with the experiment's γ, K, β rule and memory.

    An RBF with learned centers/widths gets a per-parameter γ: ``exp.gamma`` on
    the weights, ``policy.explore_centers`` (units of σ²) and
    ``policy.explore_widths`` (of log σ) on the rest, so that centers are not
    perturbed by metres.
    """
    if cfg_learner.name != "power":
        raise InputError(f"unknown learner.name {cfg_learner.name!r}; available: 'power'")
    gamma = list(exp.gamma) if not isinstance(exp.gamma, (int, float)) else float(exp.gamma)
    if isinstance(policy, RBFPolicy) and policy.n_params > policy.n_kernels * policy.out_dim:
        cp = cfg_policy or {}
        gamma = policy.exploration_rates(gamma, centers=float(cp.get("explore_centers", 0.0)),
                                         widths=float(cp.get("explore_widths", 0.0)))
    return PoWER(policy, gamma=gamma,
                 n_initial=int(exp.n_initial), n_best_importance=int(exp.n_best_importance),
                 n_best_beta=int(exp.n_best_beta), seed=seed, weighting=cfg_learner.weighting,
                 memory=exp.get("memory"), beta_max=exp.get("beta_max"))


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
    nan_rollouts: int = 0           # roll-outs stopped because the policy gave a non-finite output
    first_nan_rollout: int | None = None   # learning roll-outs done before the first of them


class ReachRunner:
    """Runs ``trials`` learning trials of a reaching experiment and writes the run directory.

    ``trial_indices``: run only these of the config's trials (trial i still uses
    seed + i), as one shard of a run split over processes.
    """

    shardable = True   # its trials may run in separate processes (parallel.py)

    def __init__(self, cfg, out_dir: Path, writer_factory=None, checkpoint: bool | None = None,
                 trial_indices=None):
        torch.set_num_threads(int(cfg.get("torch_threads", 1)))
        self.cfg = cfg
        self.exp = cfg.exp
        self.out_dir = Path(out_dir)
        self.device = _resolve_device(cfg.get("device", "cpu"))
        if int(cfg.trials) < 1:
            raise ConfigError(f"trials={cfg.trials}: need at least 1")
        with _config_context(f"robot.name={cfg.robot.name!r}"):
            self.robot = self.load_robot()
        self.check_solver()
        with _config_context(f"exp={self.exp.name!r}"):
            self.setup = self.build_setup()
        indices = range(int(cfg.trials)) if trial_indices is None else [int(i) for i in trial_indices]
        if not indices or not all(0 <= i < int(cfg.trials) for i in indices):
            raise ConfigError(f"trial indices {list(indices)} are not among the {cfg.trials} trials of the config")
        self.trials = []   # policies and learners live on the CPU: PoWER's arithmetic is tiny
        for i in indices:
            seed = int(cfg.seed) + i
            with _config_context(f"policy={cfg.policy.name!r}"):
                policy = make_policy(cfg.policy, self.setup, seed)
            with _config_context(f"learner={cfg.learner.name!r}"):
                learner = make_learner(cfg.learner, self.exp, policy, seed, cfg.policy)
            self.trials.append(Trial(i, seed, policy, learner))
        self.template = copy.deepcopy(self.trials[0].policy)   # evaluates every roll-out's θ
        if self.device.type != "cpu":   # built on the CPU, then carried over whole
            self.setup = tensors_to(self.setup, self.device)
            self.robot = self.setup.robot
            self.template = self.template.to(self.device)
        sim_kw = {k: v for k, v in cfg.sim.items() if k != "name"}
        self.dt = float(sim_kw.get("dt", 0.01))
        with _config_context(f"sim={cfg.sim.name!r}"):
            self.sim = make_sim(cfg.sim.name, self.robot, self.setup.scene, **sim_kw)
        self.steps = int(round(float(self.exp.horizon_s) / self.dt))
        self.max_batch = int(self.exp.get("max_batch", 64))
        try:
            if int(cfg.get("rollouts_per_iteration", 1)) < 1:
                raise ConfigError(f"rollouts_per_iteration={cfg.rollouts_per_iteration}: need at least 1")
            if self.steps < 1:
                raise ConfigError(f"exp.horizon_s={self.exp.horizon_s} is shorter than one control period "
                                  f"sim.dt={self.dt}")
            self.check_start()
        except BaseException:
            self.sim.close()
            raise
        self.writer_factory = writer_factory
        self.checkpointer = Checkpointer(self.out_dir) if (checkpoint if checkpoint is not None
                                                           else cfg.get("checkpoint", True)) else None
        self.iteration = 0            # completed lockstep iterations
        self._wall_before = 0.0       # wall time of earlier sessions of a resumed run

    # ------------------------------------------------- what a kind of experiment defines
    def load_robot(self) -> Robot:
        """``robot.name`` on the CPU (the setup is built there and moved to ``device`` after).

        ``robot.ee_link`` (optional) replaces the robot's end-effector link; the
        TCP offset is kept only for the robot's own end-effector link.
        """
        rc = self.cfg.robot
        ee = rc.get("ee_link")
        if ee is None:
            return Robot.load(rc.name)
        from ..robot import KNOWN_ROBOTS
        if rc.name not in KNOWN_ROBOTS:
            return Robot.load(rc.name)   # raises, listing the known robots
        spec = KNOWN_ROBOTS[rc.name]
        with _config_context(f"robot.ee_link={ee!r}"):
            return Robot.from_urdf(spec["urdf"](), str(ee), spec.get("base_link"),
                                   spec.get("tcp_offset", (0, 0, 0)) if ee == spec["end_link"] else (0, 0, 0),
                                   name=rc.name, q_home=spec["q_home"], collision_spheres=spec.get("collision_spheres"),
                                   off_chain_joint_positions=spec.get("off_chain_joint_positions"))

    def check_start(self) -> None:
        """Refuse a scene whose obstacles already overlap the arm at the start configuration."""
        scene, robot = self.setup.scene, self.robot
        if not scene.obstacles or not robot.collision_spheres:
            return
        self.sim.reset(self.setup.q0.unsqueeze(0).clone())
        clear = {k: float(v[0]) for k, v in self.sim.clearances().items()}
        bad = {k: v for k, v in clear.items() if v < 0}
        if not bad:
            return
        name = min(bad, key=bad.get)
        # Which link: the robot's collision sphere deepest inside that obstacle.
        from ..geometry import quaternion_to_matrix
        c = robot.kinematics(self.setup.q0.unsqueeze(0)).sphere_centers()[0]
        c = c @ quaternion_to_matrix(scene.base_orientation).to(c).T + torch.as_tensor(scene.base_position).to(c)
        d = scene.obstacles[name].signed_distance(c) - robot.sphere_radii.to(c)
        link = robot.collision_spheres[int(d.argmin())].link
        raise ConfigError(f"obstacle {name!r} overlaps the robot at the start configuration: link {link!r} is "
                          f"{-bad[name] * 1000:.1f} mm inside it; move the obstacle (exp.{name}) or the start "
                          f"(exp.start_q)")

    @property
    def solver_spec(self) -> dict:
        """The ``solver`` config minus ``damping``: the backend and its options (conf/solver/)."""
        spec = {str(k): v for k, v in self.cfg.solver.items() if k != "damping"}
        if not spec.get("backend"):
            raise ConfigError("solver.backend is missing (proxsuite, daqp or naive)")
        return spec

    def check_solver(self) -> None:
        """Build the configured cascade solver once, so that a bad option is named before any roll-out."""
        spec = self.solver_spec
        try:
            make_solver(spec, float(self.cfg.solver.damping))
        except (TypeError, ValueError) as e:
            opts = sorted(k for k in spec if k != "backend")
            raise ConfigError(f"solver={spec['backend']!r} with options {opts}: {e}") from e

    def extra_state(self) -> dict:
        """A subclass's own state to checkpoint beside the trials (see ``load_extra_state``)."""
        return {}

    def load_extra_state(self, state: dict) -> None:
        """Restore what ``extra_state`` returned."""

    def build_setup(self):
        """The experiment's scene, hierarchy (with a policy slot) and kernel layout."""
        return build_reach(self.exp, self.robot, solver=self.solver_spec, damping=float(self.cfg.solver.damping))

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
            base = torch.stack(bases[s:s + self.max_batch]).to(self.device)
            noise = torch.stack(noises[s:s + self.max_batch]).to(self.device)
            batch = rollout(self.setup, self.sim, self.template, base, noise, self.steps)
            out.append(self.after_rollout(batch))
        return out

    def after_rollout(self, batch):
        """Hook run on each chunk while the simulator still holds its final state (grasp: close and lift)."""
        return batch

    # ------------------------------------------------------------------ protocol
    def run(self, progress=None, resume: bool = False) -> dict:
        """Run (or, with ``resume``, continue from the checkpoint in out_dir) every trial to its end."""
        start = time.perf_counter()
        max_rollouts = int(self.exp.rollouts)
        purge = {}
        if resume:
            if self.checkpointer is None:
                raise ConfigError("resume needs checkpointing on (checkpoint=true)")
            state = self.checkpointer.load(self.trials)
            _check_same_config(state["config"], self.cfg)
            if state.get("finished"):
                return json.loads((self.out_dir / "summary.json").read_text())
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
                self._iterate(live, max_rollouts, writers, progress)
                self.iteration += 1
                if self.checkpointer is not None:
                    self.checkpointer.save(self.iteration, self.trials, _container(self.cfg), self.extra_state(),
                                           self._wall_before + time.perf_counter() - start)
        finally:
            for w in writers.values():
                w.close()
        wall = self._wall_before + time.perf_counter() - start
        summary = self._finish(wall)
        if self.checkpointer is not None:
            self.checkpointer.save(self.iteration, self.trials, _container(self.cfg), self.extra_state(), wall,
                                   finished=True)
            self.checkpointer.remove_logs()
        return summary

    def _iterate(self, live, max_rollouts: int, writers: dict, progress) -> None:
        """One lockstep iteration: every live trial's evaluation and learning roll-outs, in one batch."""
        rows = []  # (trial, kind, exploration or None)
        per_update = int(self.cfg.get("rollouts_per_iteration", 1))
        for t in live:
            n_ask = t.learner.n_initial if t.learner.n_rollouts == 0 else per_update
            n_ask = min(n_ask, max_rollouts - t.learner.n_rollouts)
            if t.learner.n_updates > t.evaluated_updates:  # θ changed since its last evaluation
                rows.append((t, "eval", None))
            rows += [(t, "learn", t.learner.ask()) for _ in range(n_ask)]
        bases = [t.learner.theta if kind == "eval" else e.base for t, kind, e in rows]
        noises = [torch.zeros_like(b) if kind == "eval" else e.noise for (t, kind, e), b in zip(rows, bases)]
        results = []
        for batch in self._run_batch(bases, noises):
            d, Q, R, ok = (v.cpu() for v in self.score(batch))
            if self.device.type != "cpu":
                batch = type(batch)(**{k: v.cpu() if isinstance(v, torch.Tensor) else v
                                       for k, v in vars(batch).items()})
            for b in range(batch.q.shape[0]):
                results.append((batch, b, d[b].item(), Q[b], R[b].item(), bool(ok[b])))
        # Evaluation first: a converged trial does not count the learning roll-out drawn beside it.
        for (t, kind, e), (batch, b, d, Q, R, ok) in zip(rows, results):
            t.min_clearance = min(t.min_clearance, batch.min_clearance[b].item())
            t.safety_slack = max(t.safety_slack, batch.safety_slack[b].item())
            if kind != "eval":
                continue
            self._note_nan(t, batch, b)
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
            self._note_nan(t, batch, b)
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

    @staticmethod
    def _note_nan(t, batch, b) -> None:
        if batch.nan_step is not None and int(batch.nan_step[b]) >= 0:
            t.nan_rollouts += 1
            if t.first_nan_rollout is None:
                t.first_nan_rollout = t.learner.n_rollouts

    # ------------------------------------------------------------------ outputs
    def _finish(self, wall: float) -> dict:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.setup.scene.to_json(self.out_dir / "scene.json", self.robot)
        trials = []
        for t in self.trials:
            d = self.out_dir / f"trial_{t.index:02d}"
            d.mkdir(exist_ok=True)
            T, n = self.steps, self.robot.n_dof
            tmp = d / "rollouts.tmp.npz"   # written whole, then renamed: a kill never leaves half a file
            np.savez_compressed(
                tmp,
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
            os.replace(tmp, d / "rollouts.npz")
            atomic_save({"policy": t.policy.state_dict(), "theta": t.learner.theta,
                         "policy_cfg": dict(self.cfg.policy), "exp": self.exp.name}, d / "policy.pt")
            trials.append({"seed": t.seed, "collided": t.collided, "converged": t.converged,
                           "rollouts": t.learner.n_rollouts, "rollouts_to_converge": t.rollouts_to_converge,
                           "min_clearance": t.min_clearance, "final_distance": t.final_distance,
                           "max_safety_slack": t.safety_slack, "nan_rollouts": t.nan_rollouts,
                           "first_nan_rollout": t.first_nan_rollout})
        summary = summarize({"exp": self.exp.name, "robot": self.robot.name, "sim": self.cfg.sim.name,
                             "policy": self.cfg.policy.name, "learner": self.cfg.learner.name,
                             "kernel_counts": list(self.setup.kernel_counts), "horizon_steps": self.steps},
                            trials, wall)
        write_summary(self.out_dir, summary)
        return summary

    def close(self):
        self.sim.close()


AGGREGATES = ("collision_trials", "converged_trials", "mean_rollouts_to_converge", "nan_trials", "wall_time_s")


def summarize(meta: dict, trials: list[dict], wall: float) -> dict:
    """summary.json's content: ``meta`` (exp, robot, ...), the per-trial entries and the figures over them."""
    conv = [t["rollouts_to_converge"] for t in trials if t["converged"]]
    return {**meta, "trials": trials,
            "collision_trials": sum(t["collided"] for t in trials),
            "converged_trials": len(conv),
            "mean_rollouts_to_converge": float(np.mean(conv)) if conv else None,
            "nan_trials": sum(t["nan_rollouts"] > 0 for t in trials),
            "wall_time_s": wall}


def write_summary(out_dir: Path, summary: dict) -> None:
    """summary.json, written whole and renamed into place."""
    tmp = Path(out_dir) / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    os.replace(tmp, Path(out_dir) / "summary.json")


def _container(cfg) -> dict:
    from omegaconf import OmegaConf
    return OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else dict(cfg)


# Keys that may differ between the sessions of one run: they do not change its results.
_SESSION_KEYS = {"progress", "resume", "torch_threads"}


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def _check_same_config(saved: dict, cfg) -> None:
    """A resumed run must have the config of the run it continues; name the keys that differ."""
    a, b = _flat(saved), _flat(_container(cfg))
    diff = sorted(k for k in set(a) | set(b) if k.split(".")[0] not in _SESSION_KEYS and a.get(k) != b.get(k))
    if diff:
        detail = "; ".join(f"{k}: run has {a.get(k)!r}, given {b.get(k)!r}" for k in diff[:5])
        raise ConfigError(f"resume: the config differs from the run's at {detail}")


def runner_class(cfg):
    """The runner for ``exp.kind`` (reach, grasp) and ``learner.name``."""
    kind = cfg.exp.get("kind")
    if kind == "reach_global" or (kind == "reach" and cfg.learner.name == "gradient"):   # issue 5: learner=gradient
        from .global_reach import GlobalReachRunner
        from .gradient_runner import GradientReachRunner
        return GlobalReachRunner if kind == "reach_global" else GradientReachRunner
    if kind == "reach":
        return ReachRunner
    if kind == "grasp":
        from .grasp import GraspRunner
        return GraspRunner
    raise ConfigError(f"exp.kind {kind!r} has no runner; available: 'reach', 'grasp', 'reach_global'")


def tensorboard_writers(run_dir: Path):
    """writer(i, purge_step) for trial i's TensorBoard directory RUN_DIR/tb/trial_XX."""
    from torch.utils.tensorboard import SummaryWriter

    def writer(i, purge_step=None):
        return SummaryWriter(str(Path(run_dir) / "tb" / f"trial_{i:02d}"), purge_step=purge_step)

    return writer


def run_experiment(cfg, out_dir: Path, resume: bool = False, workers: int | None = None) -> dict:
    """Run ``cfg``'s experiment into ``out_dir`` with a progress bar and TensorBoard per trial.

    ``resume``: continue the run whose checkpoint is in ``out_dir`` (``cfg`` must
    be its config), in as many processes as it started with.
    ``workers``: processes to split the trials over (``parallel.py``); by
    default the config's ``workers`` (auto: one per core).
    """
    from tqdm import tqdm

    from .parallel import read_manifest, resolve_workers, run_sharded

    out_dir = Path(out_dir)
    if resume:
        n, sharded = None, read_manifest(out_dir) is not None   # the layout it started with
    else:
        n = resolve_workers(cfg, workers)
        sharded = n > 1
    bar = tqdm(total=int(cfg.trials) * int(cfg.exp.rollouts), desc=cfg.exp.name, unit="roll-out",
               disable=not cfg.progress)
    with bar:
        if sharded:
            return run_sharded(cfg, out_dir, n, resume=resume, progress=bar)
        cls = runner_class(cfg)
        with _config_context(f"setting up exp={cfg.exp.name!r}"):   # a subclass's own checks of its config
            runner = cls(cfg, out_dir, writer_factory=tensorboard_writers(out_dir))
        try:
            return runner.run(progress=bar, resume=resume)
        finally:
            runner.close()
