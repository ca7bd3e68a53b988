"""The hierarchy at work: YuMi reaches for a target behind a plate without touching it.

    python scripts/demo_hierarchy.py [--gui] [--steps 400] [--out demo_hierarchy.png] [--solver proxsuite]
    python scripts/demo_hierarchy.py --view [--port 8080] [--host 127.0.0.1] [--seconds S]

Level 1 keeps the joints inside their limits (and under their speed limits),
level 2 keeps every collision sphere of the arm 1 cm clear of the plate, level 3
pulls the end-effector straight at the target (ė* = −λe). The straight line
crosses the plate, so the reach can only be met in the null space that the
avoidance leaves: the arm slides around the plate's edge. Prints the minimal
clearance that PyBullet measured and saves a PNG of the final scene.

``--view`` serves the same hierarchy in the browser instead (the ``viewer``
extra), stepped in real time in KinematicSim: drag the target and the plate
with their gizmos and the arm follows through the cascade; the page and the
terminal show the smallest clearance so far. The plate follows its gizmo at
most 0.1 m/s: the avoidance task treats it as static at each step, so it keeps
the arm clear of an obstacle that moves no faster than the arm can give way.
"""

from __future__ import annotations

import argparse

import torch

from stess_torch.geometry import Box, axis_rotation
from stess_torch.hierarchy.task_hierarchy import TaskHierarchy
from stess_torch.robot import Robot
from stess_torch.sim import BulletSim, Scene
from stess_torch.tasks import FirstOrder, PointPosition, Task, safety_tasks


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--gui", action="store_true", help="open PyBullet's window")
    ap.add_argument("--steps", type=int, default=400, help="control steps of 10 ms")
    ap.add_argument("--out", default="demo_hierarchy.png", help="PNG of the final scene")
    ap.add_argument("--solver", default="proxsuite", choices=["proxsuite", "daqp", "naive"])
    ap.add_argument("--view", action="store_true", help="serve it in the browser with draggable target and plate")
    ap.add_argument("--port", type=int, default=8080, help="--view: the page's port")
    ap.add_argument("--host", default="127.0.0.1", help="--view: interface to bind (default: this machine only)")
    ap.add_argument("--seconds", type=float, default=None, help="--view: stop after this long (default: Ctrl-C)")
    args = ap.parse_args()

    robot = Robot.load("yumi_right")
    target = torch.tensor([0.46, -0.20, 0.12], dtype=torch.float64)
    # Tilted about the horizontal so the reach slides along it instead of pushing straight into it.
    plate = Box([0.413, -0.256, 0.231], [0.07, 0.07, 0.004], axis_rotation("z", 50.0) @ axis_rotation("x", 23.0))
    scene = Scene(robot.name, obstacles={"plate": plate}, target=target.tolist())
    hierarchy = TaskHierarchy(robot, [
        *safety_tasks(robot, scene.obstacles, joint_margin=0.05, clearance_margin=0.01, clearance_name="avoid_plate"),
        Task("reach", PointPosition(target), FirstOrder(2.0)),
    ], solver=args.solver)

    if args.view:
        from stess_torch.sim import KinematicSim
        from stess_torch.viewer import DemoLoop, serve_demo

        # The reach task holds target itself and the avoidance task the plate: the gizmos move them in place.
        # 20 ms steps: one step (cascade, FK, drawing) takes ~15-30 ms on a shared laptop-class CPU.
        loop = DemoLoop(robot, scene, hierarchy, hierarchy.task("reach").definition.target, plate,
                        KinematicSim(robot, scene, dt=0.02))
        lowest = serve_demo(loop, args.host, args.port, args.seconds)
        print(f"minimal clearance arm-plate over {loop.steps} steps: {lowest:.4f} m (margin asked: 0.0100 m)")
        return

    sim = BulletSim(robot, scene, dt=0.01, gui=args.gui, colors={"plate": (0.1, 0.1, 0.1, 1.0)})
    q = sim.reset(robot.q_home)
    min_clear = float(sim.min_clearance()[0])
    for _ in range(args.steps):
        q = sim.step(hierarchy(q))
        min_clear = min(min_clear, float(sim.min_clearance()[0]))
    ee = robot.kinematics(q).ee_position()[0]
    print(f"final distance to target: {(ee - target).norm().item():.4f} m")
    print(f"minimal clearance arm-plate (PyBullet): {min_clear:.4f} m (margin asked: 0.0100 m)")
    image = sim.render(640, 480, camera={"target": [0.4, -0.25, 0.25], "distance": 0.9, "yaw": 120, "pitch": -20})
    sim.close()
    from PIL import Image

    Image.fromarray(image).save(args.out)
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
