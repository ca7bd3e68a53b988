"""Replay a trial's learned policy in PyBullet and save a picture strip (and a GIF) of the motion.

    python scripts/replay.py RUN_DIR/trial_XX [--frames 6] [--gif] [--gui]

Rebuilds the experiment from the run's own config (RUN_DIR/.hydra/config.yaml),
loads trial_XX/policy.pt and rolls the noise-free policy out through the same
hierarchy in BulletSim. Writes trial_XX/replay.png (and replay.gif).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf
from PIL import Image

from stess_torch.experiments.reach import build_reach
from stess_torch.experiments.rollout import exploring_policy
from stess_torch.experiments.runner import make_policy
from stess_torch.robot import Robot
from stess_torch.sim import BulletSim

CAMERA = {"target": [0.4, -0.25, 0.25], "distance": 0.9, "yaw": 120, "pitch": -20}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("trial_dir", type=Path)
    ap.add_argument("--frames", type=int, default=6, help="pictures in the strip")
    ap.add_argument("--gif", action="store_true", help="also write an animated GIF")
    ap.add_argument("--gui", action="store_true")
    args = ap.parse_args()

    trial = args.trial_dir
    cfg_path = trial.parent / ".hydra" / "config.yaml"
    if not (trial / "policy.pt").exists() or not cfg_path.exists():
        raise SystemExit(f"{trial} must be a trial folder of a train.py run (policy.pt, ../.hydra/config.yaml)")
    cfg = OmegaConf.load(cfg_path)
    robot = Robot.load(cfg.robot.name)
    setup = build_reach(cfg.exp, robot, solver=cfg.solver.backend, damping=float(cfg.solver.damping))
    saved = torch.load(trial / "policy.pt", weights_only=False)
    policy = make_policy(cfg.policy, setup)
    policy.load_state_dict(saved["policy"])
    log: list = []
    setup.policy_slot.set_policy(exploring_policy(policy, policy.get_flat().unsqueeze(0), None, log))

    sim = BulletSim(robot, setup.scene, dt=float(cfg.sim.dt), gui=args.gui, colors={"plate": (0.1, 0.1, 0.1, 1)})
    steps = int(round(float(cfg.exp.horizon_s) / float(cfg.sim.dt)))
    keep = set(np.linspace(0, steps, args.frames).round().astype(int).tolist())
    frames, q = [], sim.reset(setup.q0.unsqueeze(0))
    min_clear = float(sim.min_clearance()[0])
    for t in range(steps + 1):
        if t in keep or args.gif and t % 5 == 0:
            frames.append((t, sim.render(320, 240, camera=CAMERA)))
        if t == steps:
            break
        q = sim.step(setup.hierarchy(q))
        min_clear = min(min_clear, float(sim.min_clearance()[0]))
    ee = robot.kinematics(q).ee_position()[0]
    sim.close()
    strip = np.concatenate([img for t, img in frames if t in keep], axis=1)
    Image.fromarray(strip).save(trial / "replay.png")
    print(f"final distance {(ee - setup.target).norm().item():.4f} m, min clearance {min_clear:.4f} m")
    print(f"wrote {trial / 'replay.png'}")
    if args.gif:
        imgs = [Image.fromarray(img) for _, img in frames]
        imgs[0].save(trial / "replay.gif", save_all=True, append_images=imgs[1:], duration=50, loop=0)
        print(f"wrote {trial / 'replay.gif'}")


if __name__ == "__main__":
    main()
