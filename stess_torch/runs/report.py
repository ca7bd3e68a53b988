"""What a run shows a person: the paper-vs-ours table, the return curves (paper's Fig. 5) and the
run directory's report files (config.yaml, returns.png)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from .outputs import read_summary


def _fmt(v, digits: int = 1) -> str:
    if v is None:
        return "–"
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def comparison_table(summary: dict, paper: dict) -> str:
    """Markdown table of our figures beside the paper's for one experiment."""
    n = len(summary["trials"])
    rows = [
        ("collision trials", f"{paper.get('collision_trials', '–')}/10", f"{summary['collision_trials']}/{n}"),
        ("converged trials", f"{paper.get('converged_trials', '–')}/10", f"{summary['converged_trials']}/{n}"),
        ("mean roll-outs to converge", _fmt(paper.get("mean_rollouts_to_converge")),
         _fmt(summary["mean_rollouts_to_converge"])),
    ]
    lines = [f"| {summary['exp']} | paper | ours |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)


def return_curve(run_dir: Path, max_rollouts: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean learning return over roll-outs across a run's trials.

    A trial that converged keeps its last noise-free return for the remaining
    roll-outs (it would keep executing that policy); a trial that ended in a
    collision drops out of the mean from there on.
    """
    trials = read_summary(run_dir)["trials"]
    curves = []
    for i, info in enumerate(trials):
        data = np.load(Path(run_dir) / f"trial_{i:02d}" / "rollouts.npz")
        R = np.full(max_rollouts, np.nan)
        R[: len(data["R"])] = data["R"][:max_rollouts]
        if info["converged"] and len(data["R"]) < max_rollouts:
            R[len(data["R"]):] = data["eval_R"][-1]
        curves.append(R)
    with warnings.catch_warnings():  # roll-outs after every trial ended are NaN, not a warning
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.arange(1, max_rollouts + 1), np.nanmean(np.array(curves), axis=0)


def plot_returns(curves: dict, path: Path, title: str = "Average return over roll-outs") -> Path:
    """One PNG with a line per experiment: ``curves`` maps a label to (x, mean return)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for label, (x, y) in curves.items():
        ax.plot(x, y, label=label)
    ax.set_xlabel("roll-out")
    ax.set_ylabel("average return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_report(cfg, run_dir: Path) -> None:
    """RUN_DIR/config.yaml (the run's resolved config, what replay and the viewer read) and returns.png.

    Written after a finished run by every entry point (``TrialRunner.run``, ``run_experiment``, ``stess-train``).
    """
    from omegaconf import OmegaConf

    run_dir = Path(run_dir)
    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    plot_returns({cfg.exp.name: return_curve(run_dir, int(cfg.exp.rollouts))}, run_dir / "returns.png",
                 title=f"{cfg.exp.name}: average return over roll-outs")
