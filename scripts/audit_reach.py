"""Collision audit of reach runs in PyBullet: python scripts/audit_reach.py RUN_DIR [RUN_DIR ...]

Puts every configuration a run stored (each trial's learning roll-outs ``q`` and evaluation
roll-outs ``eval_q`` in ``trial_XX/rollouts.npz``) into a PyBullet world rebuilt from the run's
scene.json, and counts the configurations at which the arm's meshes touch an obstacle
(``BulletSim.clearances``, PyBullet's getClosestPoints: signed distance <= 0) or themselves
(``MeshSelfContacts``: links next to each other, fingers on one hand, and pairs that already touch
at the start configuration, as ``BulletSim`` leaves them out, aside). This is independent of the
sphere model the hierarchy keeps clear. Writes RUN_DIR/audit.json and prints
one line per run beside what the run's summary.json says.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch


def stored_configurations(run_dir: Path) -> np.ndarray:
    """(N, n) every joint configuration the run's trials stored, learning roll-outs then evaluations."""
    rows = []
    for trial in sorted(run_dir.glob("trial_*")):
        with np.load(trial / "rollouts.npz") as z:
            for key in ("q", "eval_q"):
                if key in z:
                    q = z[key]
                    rows.append(q.reshape(-1, q.shape[-1]))
    if not rows:
        raise SystemExit(f"error: {run_dir}: no trial_*/rollouts.npz with stored configurations")
    q = np.concatenate(rows)
    return q[np.isfinite(q).all(axis=1)]   # a roll-out stopped by a NaN policy keeps NaN rows


def audit(run_dir: Path) -> dict:
    """Mesh contacts over every stored configuration of one run."""
    from stess_torch.sim import BulletSim
    from stess_torch.sim.bullet_self_collision import MeshSelfContacts
    from stess_torch.sim.scene import Scene

    scene = Scene.from_json(run_dir / "scene.json")
    robot = scene.load_robot()
    sim = BulletSim(robot, scene, dt=0.01)
    self_contacts = MeshSelfContacts(robot)
    obstacle = touching_self = 0
    closest = float("inf")
    configurations = stored_configurations(run_dir)
    qs = torch.as_tensor(configurations, dtype=torch.float64)
    try:
        # the first stored row is the start of the first roll-out: pairs touching there are built to
        # (the YuMi's gripper on its flange); an arm chosen by its URDF starts touching nowhere
        at_start = set(self_contacts.touching(qs[0]))
        for q in qs:
            sim.reset(q.unsqueeze(0))
            clearances = [float(v[0]) for v in sim.clearances().values()]
            if clearances:
                closest = min(closest, min(clearances))
                obstacle += min(clearances) <= 0
            touching_self += bool(set(self_contacts.touching(q)) - at_start)
    finally:
        sim.close()
        self_contacts.close()
    summary = json.loads((run_dir / "summary.json").read_text())
    return {"configurations": len(configurations), "obstacle_contacts": int(obstacle),
            "self_contacts": int(touching_self), "self_pairs_touching_at_start": len(at_start),
            "min_obstacle_clearance_m": closest,
            "run_collision_trials": summary.get("collision_trials")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run directories (each with scene.json and trial_XX/)")
    args = ap.parse_args(argv)
    for run in args.runs:
        if not (run / "scene.json").is_file():
            print(f"error: {run}: no scene.json (not a reach run directory)", file=sys.stderr)
            return 2
        out = audit(run)
        (run / "audit.json").write_text(json.dumps(out, indent=1))
        print(run, json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
