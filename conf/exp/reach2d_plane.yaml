# Exp 3: Exp 2 plus a projection onto the vertical plane through start and target;
# the movement is learned in the plane's 2-D coordinates (u: horizontal towards the
# target, v: up), 7 x 7 = 49 kernels, 98 parameters.
defaults:
  - reach3d
  - _self_
name: reach2d_plane
avoidance: true
projection: true
kernels:
  counts: [7, 7]
  lower: [-0.15, -0.35]     # plane coordinates (m) relative to the start
  upper: [0.30, 0.10]
# Calibrated (paper: 0.001). In our units (ė* in m/s, episodic return in [0, 1])
# γ = 0.001 moves the arm ~2 cm per roll-out and learns nothing in 300; over
# 10 trials (sim=kinematic) γ = 0.15 converged 9/10 after 108 roll-outs on
# average, γ = 0.3 9/10 after 77 (docs/protocol.md "Calibration"; docs/reproduction.md).
gamma: 0.3
# Ours (paper: no window). The K best are averaged kernel by kernel; when they went
# different ways round the plate their mean goes neither way, no roll-out drawn around
# it beats the 5th best, and θ froze for good in 1 of 10 trials (seed 6: 0.35 m short
# after 300 roll-outs). Looking back over the last 50 roll-outs lets such stale
# roll-outs expire; with sim=kinematic it converged 10/10 after 82.3 on average
# (none: 9/10). README, "Calibration".
memory: 50
paper: {collision_trials: 0, converged_trials: 10, mean_rollouts_to_converge: 84.4}
