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

# Calibrated (paper: 0.00009 horizontal, 0.0006 vertical), [around the cylinder, along it]. The paper's
# horizontal std is 9.5 mm/s: over 3 trials x 60 roll-outs (seeds 0-2) the gripper crept from 225° to
# ~212° of the 195° it needs and no trial converged; with [0.001, 0.002] all 3 converged (34, 19, 30).
# 10 trials (reproduce_grasp.py, seeds 0-9): 10/10, mean 46.0 roll-outs. Probes, 10 trials x 120:
# [0.002, 0.002] 9/10 (mean of those 41.4), [0.002, 0.001] 10/10 after 53.3.
gamma: [0.001, 0.002]
reward:
  eta1: 7.0                  # eq. 9 (paper, toy)
  eta2: 1.5
paper: {converged_trials: 10, mean_rollouts_to_converge: 39.0}
