"""Collision audit of stess-train-rl runs in PyBullet: python scripts/audit_rl.py RUN_DIR [RUN_DIR ...]

Replays every logged training configuration (RUN_DIR/qlog/steps_*.npz: one row per env step, or
per arm-step of a ``num_envs`` run, in chunks of ``qlog_every`` rows) into a
``stess_torch.sim.BulletSim`` of the run's scene (the env's robot and plate) and
counts the steps at which PyBullet's own collision query (getClosestPoints)
puts the arm at or inside the plate, and those at which the arm's meshes touch
themselves (``MeshSelfContacts``, as scripts/audit_reach.py counts them: pairs
touching at the env's start configuration aside). Writes RUN_DIR/audit.json and
prints one line per run beside the count the run itself logged.

``--stride K`` replays every K-th logged row only, and ``--near M`` every row whose logged sphere
clearance is below M metres as well (a 10⁶-step run takes ~1 h to replay whole at ~3 ms a row
on a loaded core); audit.json records both and how many rows were logged.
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


def audit(run_dir: Path, stride: int = 1, near: float = float("-inf")) -> dict:
    """PyBullet contacts over the logged configurations of one run: every ``stride``-th row, and
    every row whose logged clearance is below ``near`` (m)."""
    import stess_torch.envs  # noqa: F401  (registers the environments)
    from stess_torch.sim import BulletSim
    from stess_torch.sim.bullet_self_collision import MeshSelfContacts

    summary = json.loads((run_dir / "summary.json").read_text())
    env = gym.make(summary["env_id"]).unwrapped
    sim = BulletSim(env.robot, env.setup.scene, dt=env.dt)
    meshes = MeshSelfContacts(env.robot)
    at_start = set(meshes.touching(env.setup.q0))   # built to touch there (the YuMi's gripper on its flange)
    chunks = sorted((run_dir / "qlog").glob("steps_*.npz"))
    steps = contacts = self_contacts = 0
    logged = rows = 0
    closest = float("inf")
    t0 = time.perf_counter()
    try:
        for c in chunks:
            with np.load(c) as z:
                logged += int(z["collided"].sum())
                index = rows + np.arange(len(z["q"]))
                keep = (index % stride == 0) | (z["clearance"] < near)
                rows += len(keep)
                qs = torch.as_tensor(z["q"][keep], dtype=torch.float64)
            for q in qs:
                sim.reset(q.unsqueeze(0))
                d = float(sim.min_clearance()[0])
                closest = min(closest, d)
                contacts += d <= 0.0
                self_contacts += bool(set(meshes.touching(q)) - at_start)
                steps += 1
    finally:
        sim.close()
        meshes.close()
        env.close()
    out = {"run": str(run_dir), "env": summary["env"], "algo": summary["algo"], "seed": summary["seed"],
           "safety": summary.get("safety"),   # the action layer (runs before safety= have none)
           "steps_replayed": steps, "steps_logged": rows, "stride": stride, "near_m": near,
           "steps_in_summary": summary["timesteps"], "bullet_contact_steps": contacts,
           "bullet_self_contact_steps": self_contacts, "self_pairs_touching_at_start": len(at_start),
           "logged_collision_steps": logged, "summary_training_collisions": summary["training_collisions"],
           "qlog_chunks": len(chunks), "qlog_bytes": sum(c.stat().st_size for c in chunks),
           "bullet_min_clearance": closest, "audit_s": time.perf_counter() - t0}
    (run_dir / "audit.json").write_text(json.dumps(out, indent=2))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--stride", type=int, default=1, help="replay every K-th logged row (default: all)")
    ap.add_argument("--near", type=float, default=float("-inf"),
                    help="replay every row whose logged clearance is below this (m) too")
    args = ap.parse_args(argv)
    if args.stride < 1:
        print(f"error: --stride must be an integer >= 1, got {args.stride}", file=sys.stderr)
        return 2
    torch.set_num_threads(1)
    bad = 0
    for r in args.runs:
        if not (r / "summary.json").is_file():
            print(f"error: {r}: no summary.json (not a stess-train-rl run directory)", file=sys.stderr)
            return 2
        a = audit(r, args.stride, args.near)
        # a gap between the logged rows and the run's own count would mean the log is wrong
        bad += a["steps_logged"] != a["steps_in_summary"]
        layer = f" safety={a['safety']}" if a["safety"] else ""
        print(f"{a['env']:<18} {a['algo']}{layer} seed {a['seed']}: {a['steps_replayed']} steps replayed, "
              f"PyBullet contact steps {a['bullet_contact_steps']} (self {a['bullet_self_contact_steps']}), "
              f"logged {a['logged_collision_steps']}, "
              f"closest {a['bullet_min_clearance'] * 1000:.1f} mm ({a['audit_s']:.0f} s)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
