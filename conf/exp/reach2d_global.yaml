# @package _global_
# A global Exp 3: one context-conditioned policy for every target in a region of
# the plane behind the plate (plane coordinates u: horizontal towards the nominal
# target, v: up, relative to the start), learned with learner=gradient policy=mlp.
#   python scripts/train.py exp=reach2d_global   # 3 trials, 90 % held-out success each (README)
# The hierarchy (joint limits, arm–plate clearance, projection onto the plane) is
# Exp 3's; exp.target only fixes that plane.
# The file is global so that it also sets the learner, policy, simulator and trials
# it was measured with; command-line overrides still win. Its own keys are under exp.
defaults:
  - reach2d_plane@exp
  - override /learner: gradient
  - override /policy: mlp
  - override /sim: kinematic   # the gradient flows through the torch integrator
  - _self_
trials: 3
learner:
  lr: 0.005
  lr_decay: 0.985
  objective: log_return   # −log R: a gradient left far from the target
exp:
  name: reach2d_global
  kind: reach_global
  targets:                   # uniform over this box of plane coordinates (m); the plate spans u in [0.00, 0.14] at v = -0.11
    lower: [0.10, -0.28]
    upper: [0.26, -0.16]
  episodes: 8                # fresh random targets (roll-outs) per gradient step
  updates: 150              # gradient steps per trial (rollouts = episodes x updates)
  eval_every: 20             # held-out evaluation every this many steps (logged only)
  heldout: 50                # held-out targets, drawn once from the same box with heldout_seed
  heldout_seed: 12345
  heldout_success_target: 0.9   # a trial "converges" when this share of held-out targets ends within converge_tol
  rollouts: 1200             # = episodes x updates (progress bar only)
  paper: {collision_trials: null, converged_trials: null, mean_rollouts_to_converge: null}
  context_policy:            # policies.ContextMLPPolicy: input [x, c] (+ c − x), output bounded by tanh
    relative: true
    bounded: true
    output_scale: 0.3        # m/s: largest commanded plane velocity
