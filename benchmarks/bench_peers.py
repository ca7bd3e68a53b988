"""Peers for benchmarks/bench.py: pink (Pinocchio, DAQP through qpsolvers) and mink (MuJoCo) on our arm.

Both solve the differential-IK step of a control loop on stess_torch/assets/yumi/yumi_right.urdf
with the nearest task set each library has to our bench stack (bench.yumi_stack):

  ours   joint limits + velocity limits | clearance of the arm's spheres from the plate | 3-D reach
  pink   FrameTask on the TCP (position only) + PostureTask (cost 1e-3); pink's default
         configuration and velocity limits (from the URDF); no obstacle clearance: pink's
         barriers (PositionBarrier, BodySphericalBarrier, SelfCollisionBarrier) do not keep
         the arm from an obstacle plate without adding it to a Pinocchio collision model, not done here
  mink   FrameTask on the TCP body (position only) + PostureTask (cost 1e-3); ConfigurationLimit,
         VelocityLimit (our qd_max) and CollisionAvoidanceLimit between the arm's 21 collision
         spheres and the plate, 0.01 m kept (as our clearance margin)

One step = update the kinematics at q, solve, integrate (dt = 0.01), as our step_us_b1. Damping
1e-4 everywhere (eq. 5's); the reach gain 2/s is the libraries' per-step gain 2·dt. The gripper's
two finger joints are locked (pink: pin.buildReducedModel; mink: deleted from the MjSpec), so
every arm has our 7 joints. MuJoCo reads the URDF (MjSpec.from_file) with fusestatic off, so the
fixed TCP link stays a body; the plate is added to the spec as a box geom.

``setup_pink(robot, target)`` / ``setup_mink(robot, target, plate)`` return (step(), info) or
raise ImportError when the library is not installed (``pip install -e .[bench]``).
"""

from __future__ import annotations

import numpy as np

FINGERS = ("gripper_r_joint", "gripper_r_joint_m")
DAMPING = 1e-4
POSTURE_COST = 1e-3


def setup_pink(robot, target, dt: float, reach_gain: float = 2.0):
    import pink
    import pinocchio as pin
    from pink.tasks import FrameTask, PostureTask

    full = pin.buildModelFromUrdf(str(robot.urdf_path))
    model = pin.buildReducedModel(full, [full.getJointId(n) for n in FINGERS], pin.neutral(full))
    assert list(model.names)[1:] == robot.joint_names, (list(model.names), robot.joint_names)
    data = model.createData()
    q0 = robot.q_home.numpy().copy()
    conf = pink.Configuration(model, data, q0)
    reach = FrameTask(robot.ee_link, position_cost=1.0, orientation_cost=0.0, gain=reach_gain * dt)
    reach.set_target(pin.SE3(np.eye(3), np.asarray(target, dtype=float)))
    posture = PostureTask(cost=POSTURE_COST)
    posture.set_target(q0)
    tasks = [reach, posture]
    state = {"q": q0.copy()}

    def step():
        conf.update(state["q"])   # FK and frame placements: what solve_ik's Jacobians need
        v = pink.solve_ik(conf, tasks, dt, solver="daqp", damping=DAMPING)
        state["q"] = conf.integrate(v, dt)

    tcp = conf.get_transform_frame_to_world(robot.ee_link).translation.copy()
    return step, {"tcp_at_home": tcp, "state": state, "limits": "configuration + velocity (pink defaults)",
                  "obstacle": "missing (not wired: the plate is not in a Pinocchio collision model)"}


def setup_mink(robot, target, plate, dt: float, reach_gain: float = 2.0):
    import mink
    import mujoco

    spec = mujoco.MjSpec.from_file(str(robot.urdf_path))
    spec.compiler.fusestatic = False   # keep the fixed TCP link as a body for the FrameTask
    for name in FINGERS:
        spec.delete(spec.joint(name))
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, plate.rotation.numpy().reshape(-1))
    spec.worldbody.add_geom(name="plate", type=mujoco.mjtGeom.mjGEOM_BOX, size=plate.half_extents.numpy(),
                            pos=plate.center.numpy(), quat=quat)
    model = spec.compile()
    names = [model.joint(i).name for i in range(model.njnt)]
    assert names == robot.joint_names, (names, robot.joint_names)
    plate_id = model.geom("plate").id
    arm_geoms = [i for i in range(model.ngeom) if i != plate_id]
    q0 = robot.q_home.numpy().copy()
    conf = mink.Configuration(model, q0)
    reach = mink.FrameTask(robot.ee_link, "body", position_cost=1.0, orientation_cost=0.0, gain=reach_gain * dt)
    reach.set_target(mink.SE3.from_translation(np.asarray(target, dtype=float)))
    posture = mink.PostureTask(model, cost=POSTURE_COST)
    posture.set_target(q0)
    tasks = [reach, posture]
    limits = [mink.ConfigurationLimit(model),
              mink.VelocityLimit(model, dict(zip(robot.joint_names, robot.qd_max.numpy(), strict=True))),
              mink.CollisionAvoidanceLimit(model, [(arm_geoms, [plate_id])], minimum_distance_from_collisions=0.01,
                                           collision_detection_distance=0.1)]
    state = {"q": q0.copy()}

    def step():
        conf.update(state["q"])   # mj_kinematics + mj_comPos
        v = mink.solve_ik(conf, tasks, dt, "daqp", damping=DAMPING, limits=limits)
        state["q"] = conf.integrate(v, dt)

    tcp = conf.get_transform_frame_to_world(robot.ee_link, "body").translation().copy()
    return step, {"tcp_at_home": tcp, "state": state, "arm_collision_geoms": len(arm_geoms),
                  "limits": "ConfigurationLimit + VelocityLimit + CollisionAvoidanceLimit (plate)",
                  "obstacle": "CollisionAvoidanceLimit, 21 sphere-plate pairs, 0.01 m"}
