# Exp 1 of the paper (sec. III-A): only joint limits above the learned 3-D reach.
# The paper's values are kept where they reproduce its behaviour; calibrated
# values say so next to them (docs/protocol.md, "Decisions where the paper is silent").
name: reach3d
kind: reach
avoidance: false     # Exp 2 adds arm–plate clearance above the movement
projection: false    # Exp 3 adds the projection onto a plane through start and target

geometry_robot: yumi_right           # start, target, plate and kernels below are the YuMi's; robot=panda (or any
                                     # other arm) gets them moved to its home end-effector and scaled by its reach
                                     # (experiments/reach.py, place_for_robot); null: take them as absolute
start_q: null                        # null: robot.q_home (end-effector at about (0.366, -0.312, 0.342))
target: [0.46, -0.20, 0.12]          # behind the plate, 0.27 m from the start
plate:                               # a thin plate across the straight line start -> target
  center: [0.413, -0.256, 0.231]
  half_extents: [0.07, 0.07, 0.004]
  yaw_deg: 50.0                      # edges along the horizontal direction of travel

kernels:                             # evenly spread over the 3-D search box
  count: 249                         # the paper's 249 is no full grid: the nearest grid is used (summary.json kernel_counts)
  lower: [0.26, -0.42, 0.02]
  upper: [0.56, -0.10, 0.44]

rollouts: 300              # per trial, including the initial ones (paper)
n_initial: 15              # roll-outs before the first update (paper)
n_best_importance: 5       # importance sampler over the 5 best (paper)
n_best_beta: 10            # β from the 10 best returns (paper)
memory: null               # look back over all roll-outs (paper); W: only the last W (learners/power.py)
gamma: 4.0                 # paper's γ for Exp 1/2
horizon_s: 2.0             # roll-out length; control period is sim.dt
converge_tol: 0.02         # converged when the noise-free final distance < 2 cm
reward:
  alpha1: 0.001            # eq. 8 (paper)
  alpha2: 10.0             # eq. 8 (paper)
  returns: episodic        # terminal reward × mean step reward (docs/protocol.md, "Calibration"); or reward_to_go
joint_margin: 0.05         # rad kept from every joint limit
clearance_margin: 0.01     # m kept between every arm sphere and the plate
clearance_rows: 8          # the 8 closest sphere–plate pairs: a fixed-size level
self_collision: false      # true: a self-clearance level (sphere pairs of the arm, 1 cm) under the joint limits
gains: {joint_limits: 5.0, avoidance: 5.0, projection: 5.0}
max_batch: 64              # roll-outs per batched step
paper: {collision_trials: 4, converged_trials: 0, mean_rollouts_to_converge: null}
