"""Deep RL in the safe space: stess-train-rl algo=sac env=ReachAvoid seed=0 timesteps=20000

(``python scripts/train_rl.py ...`` is the same command from a checkout; needs the ``rl`` extra,
``pip install -e ".[rl]"``.) Config: ``conf/rl.yaml``.

Trains a stable-baselines3 PPO or SAC agent on ``stess_torch/<env>-v0`` and writes into the
Hydra run directory:

* ``summary.json``: success rate of the deterministic evaluation at the end (held-out targets
  for ``*Random`` envs), collisions during training (counted from every env step's info),
  the smallest clearance over training, episodes and steps to the first successful training
  episode, wall time and where it went (env steps vs agent updates);
* ``model.zip`` (saved every ``checkpoint_every`` steps and at the end), ``tb/`` (TensorBoard);
* ``qlog/steps_XXXXXXXX.npz``: every training step's joint configuration (float32), clearance,
  collided flag and episode index, so a collision audit can replay them (scripts/audit_rl.py).

``num_envs=N`` (N > 1) trains on one batched vector env of N arms (envs/vector.py through
envs/sb3.py's ``SB3VecEnv``); the counters are over every arm's steps, and a qlog row is one
arm's step (its ``arm`` column says which; episode indices are unique over all arms).

``safety=<method>`` picks the action layer over the env's scene (stess_torch/envs/methods.py; default:
the env's own); its options are ``penalty.weight``, ``atacom.gain`` and ``lagrangian.*`` (the cost limit
and the multiplier's gains: safety/lagrangian_sb3.py puts r − λ·cost before the learner, updates λ
after every rollout and logs it as ``safety/lambda``). The evaluation runs with the same layer.

A configuration mistake ends with one line naming it, exit status 2.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys
import time
from collections.abc import Callable
from importlib.resources import files
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np
from omegaconf import DictConfig, OmegaConf

from stess_torch.errors import ConfigError

if TYPE_CHECKING:   # annotations only: SB3 and the environments load when training starts
    from stable_baselines3.common.callbacks import BaseCallback

    from stess_torch.envs.reach import SafeReachEnv
    from stess_torch.envs.training_log import AuditWrapper, VectorAudit

CONF = "pkg://stess_torch.conf"
ALGOS = ("sac", "ppo")
# name -> (Gymnasium id, safety levels on, random targets)
ENVS = {
    "ReachAvoid": ("stess_torch/ReachAvoid-v0", True, False),
    "ReachPlane": ("stess_torch/ReachPlane-v0", True, False),
    "ReachAvoidRandom": ("stess_torch/ReachAvoidRandom-v0", True, True),
    "ReachPlaneRandom": ("stess_torch/ReachPlaneRandom-v0", True, True),
    "ReachAvoidUnsafe": ("stess_torch/ReachAvoidUnsafe-v0", False, False),
    "ReachPlaneUnsafe": ("stess_torch/ReachPlaneUnsafe-v0", False, False),
}
# safety= values (stess_torch.safety.METHODS, repeated here: the package loads only when training starts)
METHODS = ("stess", "none", "penalty", "lagrangian", "qp_filter", "atacom")
ROLLOUT_STEPS = 200   # one 2 s roll-out of the paper at dt = 10 ms: the unit PoWER's figures count


def check_config(cfg: DictConfig) -> None:
    """ConfigError naming the first bad value."""
    if cfg.algo not in ALGOS:
        raise ConfigError(f"algo={cfg.algo!r}: one of {list(ALGOS)}")
    if cfg.env not in ENVS:
        raise ConfigError(f"env={cfg.env!r}: one of {list(ENVS)}")
    if not isinstance(cfg.reward_scale, (int, float)) or not cfg.reward_scale > 0:
        raise ConfigError(f"reward_scale={cfg.reward_scale!r}: a positive number")
    if cfg.safety is not None and cfg.safety not in METHODS:
        raise ConfigError(f"safety={cfg.safety!r}: one of {list(METHODS)} or null (the env's own)")
    if cfg.safety == "stess" and not ENVS[cfg.env][1]:
        raise ConfigError(f"safety=stess on env={cfg.env}: the *Unsafe envs have no clearance level; use the safe env")
    for key in ("timesteps", "checkpoint_every", "qlog_every", "eval.episodes", "eval.heldout", "torch_threads",
                "num_envs"):
        v = OmegaConf.select(cfg, key)
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise ConfigError(f"{key}={v!r}: a positive integer")
    if not isinstance(cfg.get("fast", False), bool):
        raise ConfigError(f"fast={cfg.fast!r}: true or false")


def heldout_targets(env: gym.Env, n: int, seed: int) -> np.ndarray:
    """(n, d) targets drawn once from the env's region, as the global runs draw exp.heldout."""
    import torch

    u = cast("SafeReachEnv", env.unwrapped)   # a *Random reach env (random_target: t_lower/t_upper)
    lo, hi = torch.as_tensor(u.t_lower), torch.as_tensor(u.t_upper)
    r = torch.rand(n, lo.numel(), dtype=torch.float64, generator=torch.Generator().manual_seed(seed))
    return (lo + r * (hi - lo)).numpy()


def env_kwargs(cfg: DictConfig) -> dict[str, Any]:
    """The env's keywords of the run: ``fast`` and the ``safety=`` layer (none: the env's own layer)."""
    kw: dict[str, Any] = {"fast": bool(cfg.get("fast", False))}
    if cfg.safety is None:
        return kw
    options = {"penalty": {"weight": float(cfg.penalty.weight)}, "atacom": {"gain": float(cfg.atacom.gain)}}
    return {**kw, "safety": str(cfg.safety), "safety_options": options.get(cfg.safety, {})}


def evaluate(model: Any, env_id: str, random: bool, cfg: DictConfig) -> dict[str, Any]:
    """Deterministic episodes of the trained agent: success rate, final distances, collisions."""
    env = gym.make(env_id, **env_kwargs(cfg))
    starts: list[dict[str, Any] | None]
    if random:
        targets = heldout_targets(env, int(cfg.eval.heldout), int(cfg.eval.heldout_seed))
        starts = [{"target": t} for t in targets]
    else:
        starts = [None] * int(cfg.eval.episodes)
    finals, successes, collisions, closest = [], 0, 0, float("inf")
    for k, options in enumerate(starts):
        obs, _ = env.reset(seed=int(cfg.eval.heldout_seed) + k, options=options)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, term, trunc, info = env.step(action)
            collisions += bool(info["collided"])
            closest = min(closest, float(info["min_clearance"]))
            done = term or trunc
        finals.append(float(info["distance"]))
        successes += bool(info["is_success"])
    env.close()
    return {"episodes": len(starts), "success_rate": successes / len(starts), "successes": successes,
            "collisions": collisions, "min_clearance": closest, "final_distance": finals,
            "median_final_distance": float(np.median(finals)), "heldout": random}


def _scaled(venv: Any, scale: float) -> Any:
    """An SB3 VecEnv whose rewards are ``scale`` times ``venv``'s (the vector twin of TransformReward)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class Scaled(VecEnvWrapper):
        def reset(self) -> Any:
            return self.venv.reset()

        def step_wait(self) -> Any:
            obs, reward, done, infos = self.venv.step_wait()
            return obs, reward * scale, done, infos

    return Scaled(venv)


def make_callback(audit: AuditWrapper | VectorAudit, out: Path, every: int) -> BaseCallback:
    from stable_baselines3.common.callbacks import BaseCallback

    class Audit(BaseCallback):
        """TensorBoard scalars of the audit counters; model.zip every ``every`` steps (B arms: every
        time the count passes a multiple, as it grows by B a call)."""

        def _init_callback(self) -> None:
            self._logged = self._saved = self.num_timesteps

        def _on_step(self) -> bool:
            if self.num_timesteps // ROLLOUT_STEPS > self._logged // ROLLOUT_STEPS:
                self.logger.record("audit/collisions", audit.collisions)
                self.logger.record("audit/cost_steps", audit.cost_steps)
                self.logger.record("audit/min_clearance_m", audit.min_clearance)
                self.logger.record("audit/successful_episodes", audit.successes)
                self.logger.record("audit/episodes", audit.episodes)
                self._logged = self.num_timesteps
            if self.num_timesteps // every > self._saved // every:
                save_model(self.model, out)
                self._saved = self.num_timesteps
            return True

    return Audit()


def save_model(model: Any, out: Path) -> None:
    """model.zip, written whole and renamed: a kill never leaves half a checkpoint."""
    model.save(str(out / "model.tmp.zip"), exclude=["train"])   # not our timing wrapper (it holds the env)
    os.replace(out / "model.tmp.zip", out / "model.zip")


def train(cfg: DictConfig, out: Path) -> dict[str, Any]:
    check_config(cfg)
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.monitor import Monitor

    import stess_torch.envs  # noqa: F401  (registers the environments)
    from stess_torch.envs.training_log import AuditWrapper, VectorAudit

    torch.set_num_threads(int(cfg.torch_threads))
    env_id, safe, random = ENVS[cfg.env]
    out.mkdir(parents=True, exist_ok=True)
    scale = float(cfg.reward_scale)
    audit: AuditWrapper | VectorAudit
    env: Any
    kw = env_kwargs(cfg)
    lagrangian = None
    if int(cfg.num_envs) == 1 and cfg.safety != "lagrangian":
        audit = AuditWrapper(gym.make(env_id, **kw), out / "qlog", int(cfg.qlog_every))
        # Scaled above Monitor: the agent learns from reward × scale, the logged episode returns stay the env's.
        env = gym.wrappers.TransformReward(Monitor(audit), lambda r: scale * float(r))   # r: the env's float
    else:
        from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

        from stess_torch.envs.sb3 import SB3VecEnv
        if int(cfg.num_envs) == 1:   # the Lagrangian wrapper is a VecEnv's: one arm as SB3 would wrap it
            one = AuditWrapper(gym.make(env_id, **kw), out / "qlog", int(cfg.qlog_every))
            audit = one
            venv: Any = VecMonitor(DummyVecEnv([lambda: one]))
        else:
            audit = VectorAudit(gym.make_vec(env_id, num_envs=int(cfg.num_envs),
                                             vectorization_mode="vector_entry_point", **kw),
                                out / "qlog", int(cfg.qlog_every))
            venv = VecMonitor(SB3VecEnv(audit))
        if cfg.safety == "lagrangian":   # above the Monitor: episode returns stay the env's reward
            from stess_torch.safety import LagrangeMultiplier
            from stess_torch.safety.lagrangian_sb3 import LagrangianCallback, LagrangianVecEnv
            lg = cfg.lagrangian
            venv = LagrangianVecEnv(venv, LagrangeMultiplier(float(lg.cost_limit), float(lg.lr), float(lg.kp),
                                                            float(lg.kd), float(lg.init)))
            lagrangian = LagrangianCallback(venv)
        env = _scaled(venv, scale)
    options = OmegaConf.to_container(cfg[cfg.algo], resolve=True)
    if not isinstance(options, dict):
        raise ConfigError(f"{cfg.algo}: the agent's options must be a mapping, got {options!r}")
    kwargs = {str(k): v for k, v in options.items()}
    cls = {"sac": SAC, "ppo": PPO}[cfg.algo]
    model = cls("MlpPolicy", env, seed=int(cfg.seed), verbose=0, tensorboard_log=str(out / "tb"), **kwargs)
    update_time = [0.0]
    sb3_train = model.train

    def timed_train(*a: Any, **kw: Any) -> None:   # the agent's gradient updates, timed apart from everything else
        t0 = time.perf_counter()
        sb3_train(*a, **kw)
        update_time[0] += time.perf_counter() - t0

    model.train = timed_train
    t0 = time.perf_counter()
    callbacks: list[BaseCallback] = [make_callback(audit, out, int(cfg.checkpoint_every))]
    if lagrangian is not None:
        callbacks.append(lagrangian)
    model.learn(total_timesteps=int(cfg.timesteps), callback=callbacks, progress_bar=bool(cfg.progress),
                tb_log_name=cfg.algo)
    wall_train = time.perf_counter() - t0
    audit.flush()
    save_model(model, out)
    ev = evaluate(model, env_id, random, cfg)
    wall = time.perf_counter() - t0
    steps = audit.steps
    per10k = 1e4 / max(steps, 1)
    summary = {
        "env": cfg.env, "env_id": env_id, "algo": cfg.algo, "seed": int(cfg.seed), "safe": safe,
        "safety": cfg.safety if cfg.safety is not None else ("stess" if safe else "none"),
        "lagrangian": None if lagrangian is None else lagrangian.state(),
        "random_target": random, "timesteps": steps,
        "success_rate": ev["success_rate"],           # of the evaluation at the end (held-out for *Random)
        "training_collisions": audit.collisions,     # env steps with a collision, over all of training
        "training_cost_steps": audit.cost_steps,     # env steps with info["cost"] = 1, over all of training
        "num_envs": int(cfg.num_envs),
        "collision_episodes": audit.collision_episodes,
        "min_clearance": audit.min_clearance,
        "episodes": audit.episodes, "successful_episodes": audit.successes,
        "first_success_episode": audit.first_success_episode, "first_success_step": audit.first_success_step,
        "first_success_rollouts": (None if audit.first_success_step is None
                                   else audit.first_success_step / ROLLOUT_STEPS),
        "eval": ev,
        "wall_time_s": wall,
        "time_s": {"train": wall_train, "env_step": audit.env_time, "agent_update": update_time[0],
                   "agent_other": wall_train - audit.env_time - update_time[0], "eval": wall - wall_train},
        "per_10k_steps_s": {"train": wall_train * per10k, "env_step": audit.env_time * per10k,
                            "agent_update": update_time[0] * per10k,
                            "agent_other": (wall_train - audit.env_time - update_time[0]) * per10k},
        "config": OmegaConf.to_container(cfg, resolve=True),
    }
    tmp = out / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    os.replace(tmp, out / "summary.json")
    env.close()
    return summary


def unknown_key(argv: list[str]) -> str | None:
    """One line naming the first ``KEY=VALUE`` whose key rl.yaml lacks (Hydra's own is several lines)."""
    cfg = OmegaConf.create((files("stess_torch.conf") / "rl.yaml").read_text())
    missing = object()
    for item in argv:
        if item.startswith("-") or "=" not in item:
            continue
        key = item.split("=", 1)[0].lstrip("+~")
        if key.startswith("hydra"):
            continue
        if OmegaConf.select(cfg, key, default=missing) is missing:
            return f"{item}: unknown key {key!r} (not in conf/rl.yaml)"
    return None


def _app() -> Callable[[], Any]:
    import hydra
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    @hydra.main(config_path=CONF, config_name="rl", version_base="1.3")
    def app(cfg: DictConfig) -> dict[str, Any]:
        try:
            summary = train(cfg, Path(HydraConfig.get().runtime.output_dir))
        except ConfigError as e:
            if HydraConfig.get().mode == RunMode.MULTIRUN:
                raise
            print(f"error: {e}", file=sys.stderr)
            raise SystemExit(2) from None
        print(f"{cfg.algo} on {cfg.env} (safety {summary['safety']}) seed {cfg.seed}: success "
              f"{summary['success_rate']:.2f}, "
              f"training collisions {summary['training_collisions']}, smallest clearance "
              f"{summary['min_clearance'] * 1000:.1f} mm, first success at step {summary['first_success_step']}, "
              f"wall {summary['wall_time_s']:.0f} s")
        return summary

    return app


def main() -> None:
    """The ``stess-train-rl`` console script: Hydra's command line (sys.argv)."""
    if importlib.util.find_spec("stable_baselines3") is None:
        print('error: stable-baselines3 is not installed: pip install -e ".[rl]"', file=sys.stderr)
        raise SystemExit(2)
    problem = unknown_key(sys.argv[1:])
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        raise SystemExit(2)
    _app()()


if __name__ == "__main__":
    main()
