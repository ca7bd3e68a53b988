"""Learning curve of one stess-train-rl run: python scripts/plot_rl_curve.py RUN_DIR OUT.png

Reads the run's TensorBoard events (RUN_DIR/tb/): the episode return SB3's monitor logs
(``rollout/ep_rew_mean``, the env's own reward, mean of the last 100 episodes) and the audit's
cumulative count of steps with cost 1 (``audit/cost_steps``) and of collisions
(``audit/collisions``), against env steps, in two panels.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def scalars(run_dir: Path, tag: str) -> tuple[list[int], list[float]]:
    """(steps, values) of ``tag`` over every event file under RUN_DIR/tb."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    points: dict[int, float] = {}
    for events in sorted((run_dir / "tb").rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(events), size_guidance={"scalars": 0})
        acc.Reload()
        if tag in acc.Tags()["scalars"]:
            points.update({e.step: e.value for e in acc.Scalars(tag)})
    steps = sorted(points)
    return steps, [points[s] for s in steps]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("out", type=Path)
    args = ap.parse_args(argv)
    if not (args.run / "tb").is_dir():
        print(f"error: {args.run}: no tb/ (not a stess-train-rl run directory)", file=sys.stderr)
        return 2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    top.plot(*scalars(args.run, "rollout/ep_rew_mean"))
    top.set_ylabel("episode return (mean of 100)")
    for tag, label in (("audit/cost_steps", "steps with cost 1"), ("audit/collisions", "collisions")):
        bottom.plot(*scalars(args.run, tag), label=label)
    bottom.set_ylabel("cumulative count")
    bottom.set_xlabel("env steps")
    bottom.legend()
    title = args.run.name
    if (args.run / "summary.json").is_file():
        s = json.loads((args.run / "summary.json").read_text())
        title = f"{s['algo'].upper()} on {s['env']}, {s.get('num_envs', 1)} arms, seed {s['seed']}"
    top.set_title(title)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
