# @package _global_
# A global Exp 2: one context-conditioned policy for every target in a box of the
# workspace behind (below) the plate, learned with learner=gradient policy=mlp.
#   python scripts/train.py exp=reach3d_global   # reach2d_global's settings, 1 trial (README)
# The hierarchy (joint limits, arm–plate clearance) is Exp 2's.
# The file is global so that it also sets the learner, policy, simulator and trials
# it was measured with; command-line overrides still win. Its own keys are under exp.
defaults:
  - reach3d_avoid@exp
  - override /learner: gradient
  - override /policy: mlp
  - override /sim: kinematic   # the gradient flows through the torch integrator
  - _self_
trials: 1
learner:
  lr: 0.005
  lr_decay: 0.985
  objective: log_return   # −log R: a gradient left far from the target
exp:
  name: reach3d_global
  kind: reach_global
  targets:                   # uniform over this world box (m), below the plate (plate at z = 0.231)
    lower: [0.42, -0.24, 0.10]
    upper: [0.50, -0.16, 0.16]
  episodes: 8                # fresh random targets (roll-outs) per gradient step
  updates: 150               # gradient steps per trial
  eval_every: 20             # held-out evaluation every this many steps (logged only)
  heldout: 50
  heldout_seed: 12345
  heldout_success_target: 0.9
  rollouts: 1200             # = episodes x updates (progress bar only)
  paper: {collision_trials: null, converged_trials: null, mean_rollouts_to_converge: null}
  context_policy:            # policies.ContextMLPPolicy: input [x, c] (+ c − x), output bounded by tanh
    relative: true
    bounded: true
    output_scale: 0.3        # m/s: largest commanded end-effector speed per axis
