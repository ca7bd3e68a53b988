"""Reproduce the paper's Table I and Fig. 5: the three reaching experiments, ours beside the paper's.

    python scripts/reproduce_reach.py [--jobs N] [OVERRIDES...]      e.g. sim=kinematic trials=5

Runs exp=reach3d, reach3d_avoid and reach2d_plane with the same overrides, each
into its own run directory under outputs/reproduce_reach/<date>/, then writes
table1.md (collision trials, converged trials, mean roll-outs to converge:
paper | ours) and returns.png (the three average-return curves) there.

Each experiment's trials are split into shards (``workers``, default auto: one
per core, at most ``--jobs``) and all shards run in one pool of ``--jobs``
worker processes (default: one per core), longest experiment first, so that the
cores stay busy until the last shard ends. ``workers=1`` keeps every experiment
whole, and so does ``auto`` with ``sim=kinematic``: there a control step's cost
is mostly per batch, not per arm (``pooled_workers``). A trial computes the
same in any shard (runs/parallel.py), so the figures do not depend on
either.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ["reach3d", "reach3d_avoid", "reach2d_plane"]
LONGEST_FIRST = ["reach3d_avoid", "reach2d_plane", "reach3d"]   # so that the short one fills a gap


def compose_cfg(name: str, overrides: list[str]):
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        return compose("config", overrides=[f"exp={name}", *overrides])


def run_one(name: str, overrides: list[str], run_dir: str) -> dict:
    """One experiment into ``run_dir``, in this process; returns its summary."""
    from stess_torch.runs.run import run_experiment

    cfg = compose_cfg(name, overrides)
    write_hydra_config(cfg, Path(run_dir))
    return run_experiment(cfg, run_dir, workers=1)


def write_hydra_config(cfg, run_dir: Path) -> None:
    (run_dir / ".hydra").mkdir(parents=True, exist_ok=True)
    (run_dir / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg))  # replay.py reads it


def run_shard_job(config: dict, run_dir: str, shard: int, indices: list[int]) -> dict:
    """One shard of one experiment (in a pool worker); returns the shard's summary."""
    from stess_torch.runs.parallel import run_shard

    return run_shard(config, run_dir, shard, indices)


def pooled_workers(cfg, jobs: int) -> int:
    """Shards of one experiment in the pool: ``workers`` when set, else one per job, except with
    sim=kinematic, whose experiments stay whole.

    A KinematicSim step costs mostly per batch, not per arm, so a shard pays the whole step cost
    again; with three experiments to share the cores that is lost time, while a lone experiment
    still gains from two workers (docs/scale.md, "Trials in parallel processes").
    """
    from stess_torch.runs.parallel import resolve_workers

    if str(cfg.get("workers", "auto")) == "auto" and cfg.sim.name == "kinematic":
        return 1
    return min(jobs, resolve_workers(cfg))


def run_pooled(names: list[str], overrides: list[str], out: Path, jobs: int) -> dict[str, dict]:
    """Every experiment's trials in shards, all shards in one pool of ``jobs`` processes; the merged summaries."""
    from stess_torch.runs.parallel import merge_shards, shard_indices, write_manifest

    configs, shards = {}, {}
    for name in names:
        cfg = compose_cfg(name, overrides)
        configs[name] = OmegaConf.to_container(cfg, resolve=True)
        shards[name] = shard_indices(int(cfg.trials), pooled_workers(cfg, jobs))
        write_hydra_config(cfg, out / name)
        write_manifest(out / name, configs[name], shards[name])
    # spawn: a fresh interpreter per worker, no forked torch/pybullet state.
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {(name, k): pool.submit(run_shard_job, configs[name], str(out / name), k, idx)
                   for name in LONGEST_FIRST if name in names for k, idx in enumerate(shards[name])}
        parts = {key: f.result() for key, f in futures.items()}
    summaries = {}
    for name in names:
        done = [parts[(name, k)] for k in range(len(shards[name]))]
        # An experiment's wall time: its longest shard (they ran side by side with other experiments' shards).
        summaries[name] = merge_shards(out / name, configs[name], shards[name], done,
                                       max(s["wall_time_s"] for s in done))
    return summaries


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="worker processes (each experiment's trials are split into this many shards)")
    args, overrides = ap.parse_known_args(argv)
    from stess_torch.runs.report import (
        comparison_table,
        plot_returns,
        return_curve,
    )

    out = ROOT / "outputs" / "reproduce_reach" / time.strftime("%Y-%m-%d_%H-%M-%S")
    if args.jobs > 1 and not any(o.startswith("progress=") for o in overrides):
        overrides = [*overrides, "progress=false"]   # parallel bars would interleave
    start = time.perf_counter()
    if args.jobs <= 1:
        summaries = {name: run_one(name, overrides, str(out / name)) for name in EXPERIMENTS}
    else:
        summaries = run_pooled(EXPERIMENTS, overrides, out, args.jobs)
    total = time.perf_counter() - start
    tables, curves = [], {}
    for name in EXPERIMENTS:
        cfg, summary = compose_cfg(name, overrides), summaries[name]
        table = comparison_table(summary, dict(cfg.exp.paper))
        print(table + f"\nwall time {summary['wall_time_s']:.1f} s\n")
        tables.append(table + f"\n\nwall time {summary['wall_time_s']:.0f} s, sim={cfg.sim.name}, "
                              f"policy={cfg.policy.name}, kernels {summary['kernel_counts']}\n")
        curves[name] = return_curve(out / name, int(cfg.exp.rollouts))
    (out / "table1.md").write_text("# Table I: paper | ours\n\n" + "\n".join(tables)
                                   + f"\nall three: {total:.0f} s wall with --jobs {args.jobs}\n")
    plot_returns(curves, out / "returns.png", title="Average return over roll-outs (Fig. 5)")
    print(f"all three experiments: {total:.1f} s wall (--jobs {args.jobs})")
    print(f"wrote {out / 'table1.md'} and {out / 'returns.png'}")


if __name__ == "__main__":
    main(sys.argv[1:])
