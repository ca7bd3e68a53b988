"""Compare learner/policy pairings on one experiment.

    python scripts/compare_learners.py [--exp reach2d_plane] [--trials 10]

Runs PoWER+RBF, PoWER+MLP, gradient+MLP and gradient+RBF (``sim=kinematic``:
the gradient learner trains in the torch integrator, so every pairing sees the
same simulator) and writes the table to ``docs/results/learners.md`` (and the
run directories under ``outputs/compare_learners/<exp>/``). A pairing whose
``summary.json`` is already there is read, not rerun (``--rerun`` to force).

Roll-outs count simulated episodes for every learner: PoWER's learning
roll-outs (its noise-free evaluations are not counted, docs/protocol.md#trials-convergence-and-horizon), the
gradient learner's one roll-out per step (it is noise free, so it is its own
evaluation).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# (label, overrides): the gradient learner's learning rates were picked on 1-3 trial
# probes of Exp 2/3; gradient + RBF starts θ at N(0, 0.05²) per seed (learner.init_std),
# since from θ = 0 it is deterministic and all its trials would be one trial.
PAIRINGS = [
    ("PoWER + RBF", ["learner=power", "policy=rbf"]),
    ("PoWER + MLP", ["learner=power", "policy=mlp"]),
    ("gradient + MLP", ["learner=gradient", "policy=mlp", "learner.lr=0.003"]),
    ("gradient + RBF", ["learner=gradient", "policy=rbf", "learner.lr=0.02", "learner.init_std=0.05"]),
    ("CEM + RBF (population 10, 3 elites)", ["learner=cem", "policy=rbf"]),
]


def run_pairing(exp: str, overrides: list[str], trials: int, seed: int, out: Path, rerun: bool) -> dict:
    summary = out / "summary.json"
    if summary.is_file() and not rerun:
        return json.loads(summary.read_text())
    import torch
    from hydra import compose, initialize_config_module

    from stess_torch.runs.kinds import runner_class

    torch.set_num_threads(1)
    with initialize_config_module("stess_torch.conf", version_base="1.3"):
        cfg = compose("config", overrides=[f"exp={exp}", "sim=kinematic", f"trials={trials}", f"seed={seed}",
                                           "progress=false", *overrides])
    runner = runner_class(cfg)(cfg, out)
    try:
        return runner.run()
    finally:
        runner.close()


def table(exp: str, rows: list[tuple[str, dict]]) -> str:
    lines = [(f"Learners on `{exp}` (sim=kinematic, up to the exp's roll-out limit per trial; "
              "roll-outs = simulated episodes)"), "",
             "| learner + policy | converged trials | mean roll-outs to converge | collision trials | wall time (s) |",
             "|---|---|---|---|---|"]
    for label, s in rows:
        n = len(s["trials"])
        mean = s["mean_rollouts_to_converge"]
        lines.append(f"| {label} | {s['converged_trials']}/{n} | {'–' if mean is None else f'{mean:.1f}'} | "
                     f"{s['collision_trials']}/{n} | {s['wall_time_s']:.0f} |")
    lines += ["", "Wall times are of a shared 2-core machine whose load changed between runs: not comparable."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--exp", default="reach2d_plane")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", nargs="*", default=None, help="labels to run (default: all)")
    ap.add_argument("--rerun", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "learners.md"))
    args = ap.parse_args(argv)
    base = ROOT / "outputs" / "compare_learners" / args.exp
    rows = []
    for label, overrides in PAIRINGS:
        if args.only and label not in args.only:
            continue
        slug = label.lower().replace(" + ", "_").replace(" ", "_")
        s = run_pairing(args.exp, overrides, args.trials, args.seed, base / slug, args.rerun)
        rows.append((label, s))
        print(f"{label}: {s['converged_trials']}/{len(s['trials'])} converged, "
              f"mean {s['mean_rollouts_to_converge']}, collisions {s['collision_trials']}", flush=True)
    text = table(args.exp, rows)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
