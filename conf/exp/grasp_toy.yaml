# Grasping the toy (paper sec. III-B, Fig. 6a): graspable only at certain heights from its short sides.
# Same envelope as grasp_box, but between a lower and an upper plane instead of on one: the policy
# moves the gripper around the cylinder and along it (2-D, 24 kernels, 48 parameters).
defaults:
  - grasp_box
  - _self_
name: grasp_toy

object:
  name: toy
  yaw_deg: 195.0
  mass: 0.1
  # A compound of primitives shaped like a sitting toy: a 7 cm wide body and a head (too wide for the
  # 4 cm gripper), and at each short side an arm 2 cm across at 6-9 cm height, the only part the
  # fingers can close on. 16 cm across its short sides.
  parts:
    body: {type: box, center: [0.0, 0.0, 0.06], half_extents: [0.045, 0.035, 0.06]}
    head: {type: sphere, center: [0.0, 0.0, 0.155], radius: 0.04}
    arm_front: {type: box, center: [0.0625, 0.0, 0.075], half_extents: [0.0175, 0.01, 0.015]}
    arm_back: {type: box, center: [-0.0625, 0.0, 0.075], half_extents: [0.0175, 0.01, 0.015]}
  principal_axis: {point: [0.0, 0.0, 0.075], direction: [1.0, 0.0, 0.0]}   # v: through both arms
  rgba: [0.6, 0.4, 0.25, 1.0]

envelope:
  outer_radius: 0.12         # clear of the arms (8 cm out)
  inner_radius: 0.06         # 2 cm past the arm's end
  plane_height: null
  planes: [0.03, 0.15]       # between a lower and an upper plane (toy)

kernels:
  counts: [6, 4]             # paper: 24 kernels on 2-D (48 parameters): 6 around x 4 along the axis
  angle_deg: [110.0, 230.0]

# Calibrated, [around the cylinder, along it] (paper: 0.00009 horizontal, 0.0006 vertical). The paper's
# horizontal std is 9.5 mm/s: over 3 trials x 60 roll-outs (seeds 0-2) the gripper crept from 225° to
# ~212° of the 195° it needs and no trial converged (and with beta_max: null, 10 trials x 150: 8/10,
# mean of those 61.0).
# Along the axis is the bottleneck: the gripper reaches the angle early, then comes down from the upper
# plane (0.15), and the zero weights of untried kernel rows stop it between rows (final heights pile up
# at 13.0 cm, then near 9 cm, the top of the graspable 7.5-9 cm band) until the row below draws enough
# downward noise. Hence the larger along-axis rate. 10 trials each, train.py, no collision:
#   [0.001, 0.002]  seeds 0-9: 10/10 after 46.0 (34 19 30 34 33 52 62 32 81 83); seeds 10-19: 56.0
#   [0.001, 0.004]  seeds 0-9: 10/10 after 35.0 (26 15 33 34 42 46 21 32 68 33); seeds 10-19: 37.7
#   [0.001, 0.006]  seeds 0-9: 10/10 after 39.3 (one trial 107: more noise misses the narrow band)
#   [0.002, 0.002] 9/10 (mean of those 41.4), [0.002, 0.001] 10/10 after 53.3 (120 roll-outs max)
gamma: [0.001, 0.004]
reward:
  eta1: 7.0                  # eq. 9 (paper, toy)
  eta2: 1.5
paper: {converged_trials: 10, mean_rollouts_to_converge: 39.0}
