# Exp 2: Exp 1 plus obstacle avoidance above the movement; same 3-D search space.
defaults:
  - reach3d
  - _self_
name: reach3d_avoid
avoidance: true
paper: {collision_trials: 0, converged_trials: 0, mean_rollouts_to_converge: null}
