"""The run directory's files: summary.json, each trial's rollouts.npz and policy.pt, and the config checks.

Layout (docs/protocol.md, "Training outputs"): ``summary.json`` (per-trial
entries and the figures over them), ``scene.json``, ``trial_XX/rollouts.npz``
(every configuration of every roll-out), ``trial_XX/policy.pt`` (tensors and
plain data only: it loads with ``torch.load(weights_only=True)``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CheckpointError, ConfigError
from .checkpoint import atomic_save
from .trial import Trial

__all__ = ["AGGREGATES", "summarize", "write_summary", "read_summary", "write_trial", "trial_entry", "container",
           "check_same_config", "tensorboard_writers"]

AGGREGATES = ("collision_trials", "converged_trials", "mean_rollouts_to_converge", "nan_trials", "wall_time_s")


def summarize(meta: dict, trials: list[dict], wall: float) -> dict:
    """summary.json's content: ``meta`` (exp, robot, ...), the per-trial entries and the figures over them."""
    conv = [t["rollouts_to_converge"] for t in trials if t["converged"]]
    # only runs that counted self-contacts (sim.self_collision=true) carry the key: others stay as they were
    counted = [t["self_contact_rollouts"] for t in trials if "self_contact_rollouts" in t]
    self_part = {"self_contact_trials": sum(n > 0 for n in counted)} if counted else {}
    return {**meta, "trials": trials,
            "collision_trials": sum(t["collided"] for t in trials), **self_part,
            "converged_trials": len(conv),
            "mean_rollouts_to_converge": float(np.mean(conv)) if conv else None,
            "nan_trials": sum(t["nan_rollouts"] > 0 for t in trials),
            "wall_time_s": wall}


def write_summary(out_dir: Path, summary: dict) -> None:
    """summary.json, written whole and renamed into place."""
    tmp = Path(out_dir) / "summary.json.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    os.replace(tmp, Path(out_dir) / "summary.json")


def read_summary(run_dir: Path) -> dict:
    """RUN_DIR/summary.json as a dict; a CheckpointError naming the file when it is missing or not a summary."""
    path = Path(run_dir) / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{path}: missing (the run has not finished)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path}: cannot be read as JSON ({e})") from None
    if not isinstance(summary, dict) or not isinstance(summary.get("trials"), list):
        raise CheckpointError(f"{path}: not a run's summary (expected an object with a 'trials' list)")
    return summary


def trial_entry(t: Trial) -> dict:
    """A trial's entry in summary.json."""
    entry = {"seed": t.seed, "collided": t.collided, "converged": t.converged,
             "rollouts": t.learner.n_rollouts, "rollouts_to_converge": t.rollouts_to_converge,
             "min_clearance": t.min_clearance, "final_distance": t.final_distance,
             "max_safety_slack": t.safety_slack, "nan_rollouts": t.nan_rollouts,
             "first_nan_rollout": t.first_nan_rollout}
    if t.self_contact_rollouts is not None:
        entry["self_contact_rollouts"] = t.self_contact_rollouts
    return entry


def write_trial(out_dir: Path, t: Trial, steps: int, n_dof: int, policy_cfg: dict, exp_name: str) -> Path:
    """RUN_DIR/trial_XX/{rollouts.npz, policy.pt} of trial ``t``; returns the trial directory."""
    d = Path(out_dir) / f"trial_{t.index:02d}"
    d.mkdir(parents=True, exist_ok=True)
    T, n = steps, n_dof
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
    atomic_save({"policy": t.policy.state_dict(), "theta": t.learner.theta, "policy_cfg": policy_cfg,
                 "exp": exp_name}, d / "policy.pt")
    return d


def container(cfg: Any) -> dict[Any, Any]:
    """A config mapping as plain dicts and lists (what checkpoints and policy.pt hold)."""
    from omegaconf import OmegaConf
    if not OmegaConf.is_config(cfg):
        return dict(cfg)
    out = OmegaConf.to_container(cfg, resolve=True)
    if not isinstance(out, dict):
        raise ConfigError(f"expected a config mapping, got a {type(cfg).__name__}")
    return out


# Keys that may differ between the sessions of one run: they do not change its results.
SESSION_KEYS = {"progress", "resume", "torch_threads", "view", "view_port", "view_keep"}


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def check_same_config(saved: dict, cfg) -> None:
    """A resumed run must have the config of the run it continues; name the keys that differ."""
    a, b = _flat(saved), _flat(container(cfg))
    diff = sorted(k for k in set(a) | set(b) if k.split(".")[0] not in SESSION_KEYS and a.get(k) != b.get(k))
    if diff:
        detail = "; ".join(f"{k}: run has {a.get(k)!r}, given {b.get(k)!r}" for k in diff[:5])
        raise ConfigError(f"resume: the config differs from the run's at {detail}")


def tensorboard_writers(run_dir: Path):
    """writer(i, purge_step) for trial i's TensorBoard directory RUN_DIR/tb/trial_XX."""
    from torch.utils.tensorboard import SummaryWriter

    def writer(i, purge_step=None):
        return SummaryWriter(str(Path(run_dir) / "tb" / f"trial_{i:02d}"), purge_step=purge_step)

    return writer
