"""Run a whole experiment: stess-train exp=reach3d_avoid [trials=10] [seed=0] [sim=kinematic] ...

(``python scripts/train.py ...`` is the same command from a checkout.)

Writes summary.json, scene.json, trial_XX/{rollouts.npz,policy.pt}, tb/ and
returns.png into the Hydra run directory, and prints our figures beside the paper's.

    stess-train resume=RUN_DIR          # continue a killed run (its own config)
    stess-train -m exp=reach3d,reach2d_plane seed=0,1,2   # a sweep (joblib launcher)

A run checkpoints after every iteration; resuming repeats no roll-out and loses
none. A configuration mistake (an unknown key, link or obstacle overlapping the
arm, a count that is not a whole number) ends with one line naming it, exit status 2,
and leaves no run folder behind; Ctrl-C ends with one line saying how to resume (exit
status 130). ``+KEY=VALUE`` may only add
backend options under ``solver.`` (the backend names a bad one); any other key
that the composed config lacks is refused before anything runs.
"""

from __future__ import annotations

import contextlib
import itertools
import shutil
import sys
from importlib.resources import files
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from stess_torch.errors import ConfigError, InputError
from stess_torch.runs.checkpoint import CHECKPOINT, CheckpointError, load_run_file
from stess_torch.runs.report import comparison_table
from stess_torch.runs.run import run_experiment

CONF = "pkg://stess_torch.conf"   # inside the package: found from a wheel as from a checkout
# May change between the sessions of one run.
SESSION_KEYS = ("resume", "progress", "torch_threads", "view", "view_port", "view_keep")


def _to_py(v: Any) -> Any:
    """A config node as plain Python (resolved), anything else as it is."""
    return OmegaConf.to_container(v, resolve=True) if OmegaConf.is_config(v) else v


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
        if _to_py(mine) != _to_py(theirs):
            raise ConfigError(f"resume={cfg.resume}: {item!r} differs from the run's {key}={_to_py(theirs)!r}; "
                              f"drop it to continue the run as it was started")
    for key in SESSION_KEYS:
        if key in cfg:
            OmegaConf.update(saved, key, cfg[key], force_add=True)
    return saved


def train(cfg: DictConfig) -> dict[str, Any]:
    hc = HydraConfig.get()
    out = Path(hc.runtime.output_dir)
    if cfg.get("resume"):
        cfg = resumed_config(cfg, list(hc.overrides.task))
        out = Path(cfg.resume)
    workers = None   # the config's
    if hc.mode == RunMode.MULTIRUN and str(cfg.get("workers")) == "auto":
        workers = 1      # the launcher already runs one job per core
    summary = run_experiment(cfg, out, resume=bool(cfg.get("resume")), workers=workers)   # + config.yaml, returns.png
    print(comparison_table(summary, dict(cfg.exp.paper)))
    print(f"wall time {summary['wall_time_s']:.1f} s; outputs in {out}")
    return summary


def _groups() -> set[str]:
    return {p.name for p in files("stess_torch.conf").iterdir() if p.is_dir() and p.name != "__pycache__"}


def unknown_key(argv: list[str]) -> str | None:
    """One line naming the first key override that the composed config lacks, or None.

    Hydra itself only refuses ``KEY=VALUE`` (in several lines, exit 1) and lets
    ``+KEY=VALUE`` add anything, so a typo would run silently. Composes the config
    from the group choices (each value of a swept group) and looks every key up.
    Whatever it cannot judge (a syntax error, an unknown group option, other
    config dirs) is left to Hydra's own message.
    """
    from hydra import compose, initialize_config_module
    from hydra._internal.utils import get_args_parser
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        args = get_args_parser().parse_args(argv)
        overrides = OverridesParser.create().parse_overrides(args.overrides)
    except BaseException:   # argparse exits on a bad flag: Hydra says it again
        return None
    if args.help or args.hydra_help or args.config_dir or args.config_name or args.config_path:
        return None
    groups = _groups()
    choices, keys = [], []
    for o in overrides:
        name = o.key_or_group
        if name.startswith("hydra") or o.package is not None:
            continue
        if name in groups:
            values = list(o.sweep_string_iterator()) if o.is_sweep_override() else [o.value()]
            choices.append([f"{name}={v}" for v in values])
        elif not ((o.is_add() or o.is_force_add()) and name.startswith(("solver.", "sim."))):   # backend options
            keys.append(o)
    if not keys:
        return None
    missing = object()
    combos = list(itertools.product(*choices))
    try:
        with initialize_config_module("stess_torch.conf", version_base="1.3"):
            for combo in combos:
                cfg = compose("config", overrides=list(combo))
                where = f" with {' '.join(combo)}" if len(combos) > 1 else ""   # which job of a sweep
                for o in keys:
                    present = OmegaConf.select(cfg, o.key_or_group, default=missing,
                                               throw_on_missing=False) is not missing
                    if o.is_add() and present:
                        return f"{o.input_line}: {o.key_or_group!r} is already in the config{where}; drop the +"
                    if not present:
                        return (f"{o.input_line}: unknown key {o.key_or_group!r}{where} (not in the composed "
                                f"config; + adds only solver and simulator options, +solver.KEY=VALUE, +sim.KEY=VALUE)")
    except Exception:
        return None
    return None


def holds_a_run(out: Path) -> bool:
    """Whether ``out`` holds anything of a run (results, or a checkpoint to resume), beyond Hydra's own
    .hydra/ and train.log (written before the config is even looked at)."""
    if (out / "summary.json").exists() or any(out.glob("trial_*")) or any(out.glob(f"shards/*/{CHECKPOINT}")):
        return True
    if not (out / CHECKPOINT).exists():
        return False
    try:   # a sharded run's manifest alone, written before its workers failed, is no run yet
        return "shards" not in load_run_file(out / CHECKPOINT)
    except CheckpointError:
        return True


def discard(out: Path) -> None:
    """Remove a run folder that holds no run (a config refused at once), and its exp folder if left empty."""
    if out.is_dir() and not holds_a_run(out):
        shutil.rmtree(out, ignore_errors=True)
        with contextlib.suppress(OSError):   # outputs/EXP/ is shared with other runs: only if empty
            out.parent.rmdir()


@hydra.main(config_path=CONF, config_name="config", version_base="1.3")
def app(cfg: DictConfig) -> dict[str, Any]:
    out = Path(HydraConfig.get().runtime.output_dir)
    run_dir = Path(cfg.resume) if cfg.get("resume") else out
    try:
        return train(cfg)
    except InputError as e:   # ConfigError, CheckpointError, a task's or policy's bad shape: the user's to fix
        if HydraConfig.get().mode == RunMode.MULTIRUN:
            raise       # the launcher reports which job failed
        discard(out)
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        if run_dir != out:
            discard(out)   # a resumed run writes into its own folder: Hydra's new one stays empty
        if holds_a_run(run_dir) and (run_dir / CHECKPOINT).exists():
            print(f"interrupted; resume with: stess-train resume={run_dir}", file=sys.stderr)
        else:
            discard(run_dir)
            print("interrupted before the first checkpoint; nothing to resume", file=sys.stderr)
        raise SystemExit(130) from None


def main() -> None:
    """The ``stess-train`` console script: Hydra's command line (sys.argv)."""
    problem = unknown_key(sys.argv[1:])
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        raise SystemExit(2)
    app()


if __name__ == "__main__":
    main()
