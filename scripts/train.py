"""Run a whole experiment: python scripts/train.py exp=reach3d_avoid [trials=10] [seed=0] [sim=kinematic] ...

Writes summary.json, scene.json, trial_XX/{rollouts.npz,policy.pt}, tb/ and
returns.png into the Hydra run directory, and prints our figures beside the paper's.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from stess_torch.experiments.report import comparison_table, plot_returns, return_curve
from stess_torch.experiments.runner import run_experiment

CONF = str(Path(__file__).resolve().parents[1] / "conf")


@hydra.main(config_path=CONF, config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    out = Path(HydraConfig.get().runtime.output_dir)
    summary = run_experiment(cfg, out)
    (out / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    plot_returns({cfg.exp.name: return_curve(out, int(cfg.exp.rollouts))}, out / "returns.png",
                 title=f"{cfg.exp.name}: average return over roll-outs")
    print(comparison_table(summary, dict(cfg.exp.paper)))
    print(f"wall time {summary['wall_time_s']:.1f} s; outputs in {out}")
    return summary


if __name__ == "__main__":
    main()
