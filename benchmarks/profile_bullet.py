"""What PyBullet's physics step costs inside a training run, and how well it tracks the commanded q̇.

    python benchmarks/profile_bullet.py [TRAIN OVERRIDES...]
    e.g. python benchmarks/profile_bullet.py exp=reach3d_avoid workers=1 trials=5 exp.rollouts=40 \
        +sim.constraint_solver=dantzig

Runs scripts/train.py in this process (so ``workers=1``: a pool's workers would not be timed)
with two wrappers: every ``pybullet.stepSimulation`` call is timed, and every ``BulletSim.step``
compares the joints it reaches with q + dt·q̇ (the per-step tracking error). Prints both
distributions after the run (docs/scale.md, "Where a B = 1 step goes").
"""

from __future__ import annotations

import runpy
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
import stess_torch.sim.bullet as bullet  # noqa: E402


def main() -> None:
    step_s: list[float] = []
    tracking: list[float] = []
    physics_step = bullet.pb.stepSimulation
    sim_step = bullet.BulletSim.step

    def timed_physics_step(**kw):
        t0 = time.perf_counter()
        out = physics_step(**kw)
        step_s.append(time.perf_counter() - t0)
        return out

    def tracked_step(self, qdot):
        q0 = self.q.clone()
        out = sim_step(self, qdot)
        tracking.append(float((self.q - (q0 + self.dt * torch.as_tensor(qdot, dtype=q0.dtype))).abs().max()))
        return out

    bullet.pb.stepSimulation = timed_physics_step   # the module's own reference: BulletSim calls pb.stepSimulation
    bullet.BulletSim.step = tracked_step
    sys.argv = [str(ROOT / "scripts" / "train.py"), *sys.argv[1:]]
    try:
        runpy.run_path(sys.argv[0], run_name="__main__")
    except SystemExit as e:   # Hydra's main exits; the figures are still wanted after a normal end
        if e.code not in (0, None):
            raise
    finally:
        bullet.pb.stepSimulation, bullet.BulletSim.step = physics_step, sim_step
    if not step_s:
        print("no PyBullet step ran (sim=bullet? workers=1?)", file=sys.stderr)
        return
    us = np.array(step_s) * 1e6
    err = np.array(tracking)
    print(f"stepSimulation: {us.size} calls, mean {us.mean():.1f} us, percentiles 50/90/99 "
          f"{np.percentile(us, 50):.1f} / {np.percentile(us, 90):.1f} / {np.percentile(us, 99):.1f} us, "
          f"total {us.sum() / 1e6:.1f} s")
    print(f"tracking error |q_next - (q + dt*qdot)| per BulletSim.step: median {np.median(err):.2e}, "
          f"99th percentile {np.percentile(err, 99):.2e} rad")


if __name__ == "__main__":
    main()
