"""Reproduce the paper's grasping results (sec. III-B, Figs. 8 and 9) in PyBullet, ours beside the paper's.

    python scripts/reproduce_grasp.py [OVERRIDES...]      e.g. trials=3 exp.rollouts=60

Runs exp=grasp_box and exp=grasp_toy with the same overrides, each into its own
run directory under outputs/reproduce_grasp/<date>/, then writes there:

- grasp_table.md: converged trials, mean roll-outs to converge, collision trials
  (paper | ours) and wall times;
- returns.png: the average return over roll-outs of both objects (Fig. 8);
- <exp>/trial_00/replay_compare.png (+ GIFs): trial 0's initial grasp above its
  learned one (Fig. 9).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from hydra import compose, initialize_config_module
from omegaconf import OmegaConf

from stess_torch.cli.replay import compare_grasps
from stess_torch.runs.checkpoint import load_run_file
from stess_torch.runs.report import plot_returns, return_curve
from stess_torch.runs.run import run_experiment

ROOT = Path(__file__).resolve().parents[1]

EXPERIMENTS = ["grasp_box", "grasp_toy"]


def _fmt(v, digits=1):
    return "–" if v is None else (f"{v:.{digits}f}" if isinstance(v, float) else str(v))


def grasp_table(rows: list[tuple[dict, dict]]) -> str:
    """Markdown: one column pair (paper | ours) per experiment."""
    head = "| | " + " | ".join(f"`{s['exp']}` paper | ours" for s, _ in rows) + " |"
    sep = "|---|" + "---|---|" * len(rows)
    lines = [head, sep]

    def row(label, paper_key, ours):
        cells = []
        for s, p in rows:
            pv = p.get(paper_key) if paper_key else None
            pv = f"{pv}/10" if paper_key in ("converged_trials", "collision_trials") and pv is not None else _fmt(pv)
            cells += [pv if paper_key else "", ours(s)]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")

    row("converged trials", "converged_trials", lambda s: f"{s['converged_trials']}/{len(s['trials'])}")
    row("mean roll-outs to converge", "mean_rollouts_to_converge", lambda s: _fmt(s["mean_rollouts_to_converge"]))
    row("trials with an arm–table collision", "collision_trials",
        lambda s: f"{s['collision_trials']}/{len(s['trials'])}")
    row("smallest arm–table clearance (mm)", None,
        lambda s: f"{1e3 * min(t['min_clearance'] for t in s['trials']):.1f}")
    row("roll-outs to converge per trial", None,
        lambda s: ", ".join(_fmt(t["rollouts_to_converge"]) for t in s["trials"]))
    row("wall time (s)", None, lambda s: f"{s['wall_time_s']:.0f}")
    return "\n".join(lines)


def main(overrides: list[str]) -> None:
    out = ROOT / "outputs" / "reproduce_grasp" / time.strftime("%Y-%m-%d_%H-%M-%S")
    rows, curves = [], {}
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        for name in EXPERIMENTS:
            cfg = compose("config", overrides=[f"exp={name}", *overrides])
            run_dir = out / name
            (run_dir / ".hydra").mkdir(parents=True, exist_ok=True)
            (run_dir / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg))  # replay.py reads it
            summary = run_experiment(cfg, run_dir)
            rows.append((summary, dict(cfg.exp.paper)))
            print(grasp_table(rows[-1:]) + "\n")
            x, y = return_curve(run_dir, int(cfg.exp.rollouts))
            last = max(int(t["rollouts"]) for t in summary["trials"])
            curves[name] = (x[:last], y[:last])
            saved = json.loads((run_dir / "summary.json").read_text())
            if saved["trials"]:
                saved_policy = load_run_file(run_dir / "trial_00" / "policy.pt")
                compare_grasps(run_dir / "trial_00", cfg, saved_policy, frames_n=6, gif=True)
    cfg_note = " ".join(overrides) or "defaults"
    table = grasp_table(rows)
    (out / "grasp_table.md").write_text(
        "# Grasping (sec. III-B): paper | ours\n\n" + table
        + f"\n\nPyBullet, overrides: {cfg_note}; trial i uses seed + i.\n")
    plot_returns(curves, out / "returns.png", title="Average return over roll-outs (Fig. 8)")
    print(table)
    print(f"wrote {out / 'grasp_table.md'} and {out / 'returns.png'}")


if __name__ == "__main__":
    main(sys.argv[1:])
