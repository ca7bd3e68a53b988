"""Run a whole experiment: python scripts/train.py exp=reach3d_avoid [trials=10] [seed=0] [sim=kinematic] ...

Writes summary.json, scene.json, trial_XX/{rollouts.npz,policy.pt}, tb/ and
returns.png into the Hydra run directory, and prints our figures beside the paper's.

    python scripts/train.py resume=RUN_DIR          # continue a killed run (its own config)
    python scripts/train.py -m exp=reach3d,reach2d_plane seed=0,1,2   # a sweep (joblib launcher)

A run checkpoints after every iteration; resuming repeats no roll-out and loses
none. A configuration mistake (an unknown key, link or obstacle overlapping the
arm) ends with one line naming it, exit status 2.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from stess_torch.experiments.checkpoint import CHECKPOINT, CheckpointError, load_run_file
from stess_torch.experiments.report import comparison_table, plot_returns, return_curve
from stess_torch.experiments.runner import ConfigError, run_experiment

CONF = str(Path(__file__).resolve().parents[1] / "conf")
SESSION_KEYS = ("resume", "progress", "torch_threads")   # may change between the sessions of one run


def resumed_config(cfg: DictConfig, overrides: list[str]) -> DictConfig:
    """The config saved in ``cfg.resume``'s checkpoint; command-line keys must agree with it."""
    run_dir = Path(cfg.resume)
    path = run_dir / CHECKPOINT
    if not path.exists():
        raise ConfigError(f"resume={cfg.resume}: no {CHECKPOINT} there (not a run directory, or a run "
                          f"started before checkpoints)")
    try:   # weights_only: a run directory from someone else must not run their code
        state = load_run_file(path)
    except CheckpointError as e:
        raise CheckpointError(f"resume={cfg.resume}: {e}") from None
    if not isinstance(state.get("config"), dict):
        raise CheckpointError(f"resume={cfg.resume}: {path} holds no 'config' dict")
    saved = OmegaConf.create(state["config"])
    for item in overrides:
        key = item.split("=", 1)[0].lstrip("+~")
        if key.split(".")[0] in SESSION_KEYS or key.startswith("hydra"):
            continue
        mine, theirs = OmegaConf.select(cfg, key), OmegaConf.select(saved, key)
        to_py = (lambda v: OmegaConf.to_container(v, resolve=True) if OmegaConf.is_config(v) else v)
        if to_py(mine) != to_py(theirs):
            raise ConfigError(f"resume={cfg.resume}: {item!r} differs from the run's {key}={to_py(theirs)!r}; "
                              f"drop it to continue the run as it was started")
    for key in SESSION_KEYS:
        if key in cfg:
            OmegaConf.update(saved, key, cfg[key], force_add=True)
    return saved


def train(cfg: DictConfig) -> dict:
    hc = HydraConfig.get()
    out = Path(hc.runtime.output_dir)
    if cfg.get("resume"):
        cfg = resumed_config(cfg, list(hc.overrides.task))
        out = Path(cfg.resume)
    workers = None   # the config's
    if hc.mode == RunMode.MULTIRUN and str(cfg.get("workers")) == "auto":
        workers = 1      # the launcher already runs one job per core
    summary = run_experiment(cfg, out, resume=bool(cfg.get("resume")), workers=workers)
    (out / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    plot_returns({cfg.exp.name: return_curve(out, int(cfg.exp.rollouts))}, out / "returns.png",
                 title=f"{cfg.exp.name}: average return over roll-outs")
    print(comparison_table(summary, dict(cfg.exp.paper)))
    print(f"wall time {summary['wall_time_s']:.1f} s; outputs in {out}")
    return summary


@hydra.main(config_path=CONF, config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    try:
        return train(cfg)
    except (ConfigError, CheckpointError) as e:
        if HydraConfig.get().mode == RunMode.MULTIRUN:
            raise       # the launcher reports which job failed
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
