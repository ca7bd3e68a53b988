"""A safe hierarchy on YuMi, stepped in a simulator.

    python examples/01_safe_hierarchy.py [--steps 400] [--sim kinematic|bullet]
    python examples/01_safe_hierarchy.py --view [--port 8080] [--host 127.0.0.1] [--seconds S]

Level 1 keeps the joints inside their limits, level 2 keeps every collision
sphere of the arm 1 cm clear of a tilted plate, level 3 pulls the hand straight
at a target behind the plate. The straight line crosses the plate, so the reach
is met only in the null space the avoidance leaves: the arm slides round the
plate's edge. Prints the smallest clearance over the run and each level's
largest slack (a safety level's slack stays ~0; the reach's is what it gave up).

``--view`` serves the same hierarchy in the browser instead (the ``viewer``
extra), stepped in real time in KinematicSim: drag the target and the plate with
their gizmos and the arm follows through the cascade; the page and the terminal
show the smallest clearance so far. The plate follows its gizmo at most 0.1 m/s:
the avoidance task takes it as static at each step, so it keeps the arm clear of
an obstacle that moves no faster than the arm can give way.
"""

from __future__ import annotations

import argparse

import stess_torch as st


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=400, help="control steps of 10 ms")
    ap.add_argument("--sim", default="kinematic", choices=["kinematic", "bullet"])
    ap.add_argument("--view", action="store_true", help="serve it in the browser with draggable target and plate")
    ap.add_argument("--port", type=int, default=8080, help="--view: the page's port")
    ap.add_argument("--host", default="127.0.0.1", help="--view: interface to bind (default: this computer only)")
    ap.add_argument("--seconds", type=float, default=None, help="--view: stop after this long (default: Ctrl-C)")
    args = ap.parse_args()

    robot = st.Robot.load("yumi_right")
    target = [0.46, -0.20, 0.12]
    plate = st.Box([0.413, -0.256, 0.231], [0.07, 0.07, 0.004],
                   st.axis_rotation("z", 50.0) @ st.axis_rotation("x", 23.0))
    scene = st.Scene(robot.name, obstacles={"plate": plate}, target=target)
    levels = [*st.safety_tasks(robot, scene.obstacles, joint_margin=0.05, clearance_margin=0.01),
              st.Task("reach", st.PointPosition(target), st.FirstOrder(2.0))]
    hierarchy = st.TaskHierarchy(robot, levels)
    if args.view:
        from stess_torch.viewer import DemoLoop, serve_demo

        # The reach task holds the target and the clearance task the plate: the gizmos move them in place.
        # 20 ms steps leave time for one step and its drawing in real time.
        loop = DemoLoop(robot, scene, hierarchy, hierarchy.task("reach").definition.target, plate,
                        st.KinematicSim(robot, scene, dt=0.02))
        lowest = serve_demo(loop, args.host, args.port, args.seconds)
        print(f"smallest clearance arm-plate: {lowest:.4f} m over {loop.steps} steps (margin asked 0.0100 m)")
        return
    sim = st.make_sim(args.sim, robot, scene, dt=0.01)

    q = sim.reset(robot.q_home.unsqueeze(0))
    min_clearance = float(sim.min_clearance()[0])
    max_slack = [0.0] * len(levels)
    for _ in range(args.steps):
        step = hierarchy.step(q)
        for i, slack in enumerate(step.solution.slacks):
            max_slack[i] = max(max_slack[i], float(slack.abs().max()))
        q = sim.step(step.qdot)
        min_clearance = min(min_clearance, float(sim.min_clearance()[0]))

    distance = float((robot.kinematics(q).ee_position()[0] - scene.target.to(q)).norm())
    print(f"final distance to target: {distance:.4f} m")
    print(f"smallest clearance arm-plate: {min_clearance:.4f} m (margin asked 0.0100 m)")
    for task, slack in zip(levels, max_slack, strict=True):
        print(f"largest slack of level {task.name}: {slack:.2e}")
    sim.close()


if __name__ == "__main__":
    main()
