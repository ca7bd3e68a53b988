"""Return and cumulative cost against env steps, one line per safety layer:
python scripts/plot_safe_methods.py RUN_DIR [RUN_DIR ...] --out PNG

Reads each stess-train-rl run's TensorBoard events (RUN_DIR/tb/*/events.*): the mean episode
return of the env's reward (``rollout/ep_rew_mean``; for ``safety=penalty`` that reward holds the
penalty, for ``lagrangian`` it is the task reward, before λ) and the cumulative count of cost > 0
steps (``audit/cost_steps``), and its summary.json's ``safety``. Runs of one layer (seeds) are
drawn as their mean with the range between the lowest and the highest seed.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

TAGS = (("rollout/ep_rew_mean", "mean episode return (env reward)"), ("audit/cost_steps", "cost > 0 steps, cumulative"))


def scalars(run: Path, tag: str) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values) of one TensorBoard scalar of a run (empty when it was never logged)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    steps, values = [], []
    for f in sorted(run.glob("tb/*/events.*")):
        ea = EventAccumulator(str(f))
        ea.Reload()
        if tag in ea.Tags()["scalars"]:
            for e in ea.Scalars(tag):
                steps.append(e.step)
                values.append(e.value)
    return np.asarray(steps), np.asarray(values)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--title", default="")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    layers: dict[str, list[Path]] = defaultdict(list)
    for r in args.runs:
        if not (r / "summary.json").is_file():
            print(f"error: {r}: no summary.json (not a stess-train-rl run directory)", file=sys.stderr)
            return 2
        s = json.loads((r / "summary.json").read_text())
        layers[s.get("safety") or ("stess" if s["safe"] else "none")].append(r)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, (tag, label) in zip(axes, TAGS, strict=True):
        for layer, runs in layers.items():
            curves = [scalars(r, tag) for r in runs]
            curves = [c for c in curves if len(c[0])]
            if not curves:
                continue
            grid = np.unique(np.concatenate([c[0] for c in curves]))
            ys = np.stack([np.interp(grid, x, y) for x, y in curves])
            line = ax.plot(grid, ys.mean(0), label=f"{layer} ({len(curves)} seed{'s' if len(curves) > 1 else ''})")
            if len(curves) > 1:
                ax.fill_between(grid, ys.min(0), ys.max(0), alpha=0.2, color=line[0].get_color())
        ax.set_xlabel("env steps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    if args.title:
        fig.suptitle(args.title)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
