# Grasping the box (paper sec. III-B, Fig. 6b): graspable at all heights from its short sides.
# Grasp envelope: gripper vertical axis along the cylinder axis, approach axis at it, end-effector
# point on the outer cylinder during the roll-out (inner one to close in) and on a single plane;
# the policy moves the gripper around the cylinder only (1-D, 11 kernels, 11 parameters).
name: grasp_box
kind: grasp
start_q: null                # null: robot.q_home (gripper above the table, pointing down)

table:                       # top face at z = 0, where the YuMi stands
  center: [0.45, -0.15, -0.02]
  half_extents: [0.35, 0.45, 0.02]

object:
  name: box
  position: [0.45, -0.15, 0.0]   # object frame: centre of the footprint on the table
  yaw_deg: 180.0                 # object x (its long axis) points from the centre to the reachable short side
  mass: 0.1
  friction: 1.0
  # 12 x 2.5 x 10 cm: 2.5 cm across its short sides (the open fingers' pads are 4 cm apart),
  # 12 cm across its long ones, so only the short sides fit the gripper, at any height.
  parts:
    body: {type: box, center: [0.0, 0.0, 0.05], half_extents: [0.06, 0.0125, 0.05]}
  principal_axis: {point: [0.0, 0.0, 0.06], direction: [1.0, 0.0, 0.0]}   # v of eq. 9 (object frame)
  # The palm's two 4.4 cm collision spheres over-cover the real 5 x 6 x 8 cm gripper body and reach
  # past the finger pads; in PyBullet the object ignores them (it collides with the fingers and the arm).
  no_contact_links: [gripper_r_base]
  rgba: [0.85, 0.6, 0.3, 1.0]

envelope:
  outer_radius: 0.10         # m around the object's vertical axis: the roll-out's cylinder (clear of the box)
  inner_radius: 0.04         # the end face is 6 cm out: the fingertip point closes in 2 cm past it
  plane_height: 0.06         # a single plane (box); the palm sphere keeps the table margin above 5 cm
  vertical_axis: [0.0, 1.0, 0.0]   # gripper_r_tcp axis that stays vertical (the fingers close along its x)
  approach_axis: [0.0, 0.0, 1.0]   # gripper_r_tcp approach axis, aimed at the cylinder axis

kernels:
  counts: [11]               # paper: 11 kernels on 1-D
  angle_deg: [110.0, 230.0]  # around the cylinder (from world x), the arc the right arm reaches at this height

grasp:
  approach_s: 1.2
  close_s: 1.0
  lift_s: 1.0
  lift_speed: 0.06           # m/s: lifts 6 cm
  finger_speed: 0.025        # m/s, the YuMi gripper's top speed (docs/protocol.md, "The YuMi arm")
  success_opening: 0.005     # m finger joint value: below it the grasp is empty (pads touch at 0.005)
  success_rise: 0.03         # m the object must rise (half the lift)

rollouts: 300
n_initial: 8                 # paper
n_best_importance: 5         # as the reaching experiments (paper)
n_best_beta: 7               # paper
memory: null                 # look back over all roll-outs (paper; learners/power.py)
# Paper's value. (A probe on an earlier version of this scene, 3 trials, suggested 0.002; over 10 trials,
# seeds 0-9, 0.002 converged after 36.0 roll-outs on average, one trial stalling until 266, while 0.001
# converged in 10/10 after 13.0: 16, 19, 9, 12, 13, 20, 9, 9, 14, 9.)
gamma: 0.001
beta_max: 1.0                # ours: β = 1/Σr² explodes for eq. 9's tiny rewards (e^-700d); capped at the initial level
horizon_s: 3.0               # roll-out length; the grasp phase follows
reward:
  eta1: 700.0                # eq. 9 (paper, box)
  eta2: 1.0
joint_margin: 0.05
clearance_margin: 0.01       # m between every arm sphere and the table
clearance_rows: 6
gains: {joint_limits: 5.0, avoidance: 5.0, envelope: 4.0}
max_batch: 64
# The cascade backend for this experiment (the solver group's damping still applies): the same eq. 5
# cascade; on these small batches DAQP is several times faster than ProxSuite.
# null: use solver.backend.
solver_backend: daqp
paper: {converged_trials: 10, mean_rollouts_to_converge: 16.3}   # the paper reports no collision count for grasping
