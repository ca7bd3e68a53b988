"""Collision audit of stess-train-rl runs in PyBullet: python scripts/audit_rl.py RUN_DIR [RUN_DIR ...]

Replays every logged training configuration (RUN_DIR/qlog/steps_*.npz) into a
``stess_torch.sim.BulletSim`` of the run's scene (the env's robot and plate) and
counts the steps at which PyBullet's own collision query (getClosestPoints)
puts the arm at or inside the plate. Writes RUN_DIR/audit.json and prints one
line per run beside the count the run itself logged.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch


def audit(run_dir: Path) -> dict:
    """PyBullet contacts over every logged configuration of one run."""
    import stess_torch.envs  # noqa: F401  (registers the environments)
    from stess_torch.sim import BulletSim

    summary = json.loads((run_dir / "summary.json").read_text())
    env = gym.make(summary["env_id"]).unwrapped
    sim = BulletSim(env.robot, env.setup.scene, dt=env.dt)
    chunks = sorted((run_dir / "qlog").glob("steps_*.npz"))
    steps = contacts = 0
    logged = 0
    closest = float("inf")
    t0 = time.perf_counter()
    for c in chunks:
        z = np.load(c)
        logged += int(z["collided"].sum())
        for q in torch.as_tensor(z["q"], dtype=torch.float64):
            sim.reset(q.unsqueeze(0))
            d = float(sim.min_clearance()[0])
            closest = min(closest, d)
            contacts += d <= 0.0
            steps += 1
    sim.close()
    env.close()
    out = {"run": str(run_dir), "env": summary["env"], "algo": summary["algo"], "seed": summary["seed"],
           "safety": summary.get("safety"),   # the action layer (runs before safety= have none)
           "steps_replayed": steps, "steps_in_summary": summary["timesteps"], "bullet_contact_steps": contacts,
           "logged_collision_steps": logged, "summary_training_collisions": summary["training_collisions"],
           "bullet_min_clearance": closest, "audit_s": time.perf_counter() - t0}
    (run_dir / "audit.json").write_text(json.dumps(out, indent=2))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    bad = 0
    for r in args.runs:
        if not (r / "summary.json").is_file():
            print(f"error: {r}: no summary.json (not a stess-train-rl run directory)", file=sys.stderr)
            return 2
        a = audit(r)
        # a gap between PyBullet's count and the run's own would mean the log or the sim is wrong
        bad += a["steps_replayed"] != a["steps_in_summary"]
        layer = f" safety={a['safety']}" if a["safety"] else ""
        print(f"{a['env']:<18} {a['algo']}{layer} seed {a['seed']}: {a['steps_replayed']} steps replayed, "
              f"PyBullet contact steps {a['bullet_contact_steps']}, logged {a['logged_collision_steps']}, "
              f"closest {a['bullet_min_clearance'] * 1000:.1f} mm ({a['audit_s']:.0f} s)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
