"""Reproduce the paper's Table I and Fig. 5: the three reaching experiments, ours beside the paper's.

    python scripts/reproduce_reach.py [OVERRIDES...]      e.g. sim=kinematic trials=5

Runs exp=reach3d, reach3d_avoid and reach2d_plane with the same overrides, each
into its own run directory under outputs/reproduce_reach/<date>/, then writes
table1.md (collision trials, converged trials, mean roll-outs to converge:
paper | ours) and returns.png (the three average-return curves) there.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from stess_torch.experiments.report import comparison_table, plot_returns, return_curve
from stess_torch.experiments.runner import run_experiment

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ["reach3d", "reach3d_avoid", "reach2d_plane"]


def main(overrides: list[str]) -> None:
    out = ROOT / "outputs" / "reproduce_reach" / time.strftime("%Y-%m-%d_%H-%M-%S")
    tables, curves = [], {}
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        for name in EXPERIMENTS:
            cfg = compose("config", overrides=[f"exp={name}", *overrides])
            run_dir = out / name
            (run_dir / ".hydra").mkdir(parents=True, exist_ok=True)
            (run_dir / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg))  # replay.py reads it
            summary = run_experiment(cfg, run_dir)
            table = comparison_table(summary, dict(cfg.exp.paper))
            print(table + f"\nwall time {summary['wall_time_s']:.1f} s\n")
            tables.append(table + f"\n\nwall time {summary['wall_time_s']:.0f} s, sim={cfg.sim.name}, "
                                  f"policy={cfg.policy.name}, kernels {summary['kernel_counts']}\n")
            curves[name] = return_curve(run_dir, int(cfg.exp.rollouts))
    (out / "table1.md").write_text("# Table I: paper | ours\n\n" + "\n".join(tables))
    plot_returns(curves, out / "returns.png", title="Average return over roll-outs (Fig. 5)")
    print(f"wrote {out / 'table1.md'} and {out / 'returns.png'}")


if __name__ == "__main__":
    main(sys.argv[1:])
