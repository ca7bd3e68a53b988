# Deep RL inside the safe space: stess-train-rl algo=sac env=ReachAvoid seed=0 timesteps=20000
# env: ReachAvoid (Exp 2), ReachPlane (Exp 3), ReachAvoidRandom / ReachPlaneRandom (a new target per
# episode; judged on a fixed held-out set), ReachAvoidUnsafe / ReachPlaneUnsafe (the unconstrained
# baseline: joint limits only, a collision ends the episode with −1). Ids: stess_torch/<env>-v0.
algo: sac            # sac or ppo; its stable-baselines3 keyword arguments are under sac: / ppo:
env: ReachAvoid
seed: 0
timesteps: 20000     # environment steps (10 ms each; a 2 s roll-out is 200)
num_envs: 1          # > 1: one batched vector env of that many arms (stess_torch/envs/vector.py)
fast: false          # the envs' compiled pieces (C++ level loop, chain, rows, self-contact check; ~1e-12 off)
torch_threads: 1     # small MLPs: extra intra-op threads only spin, the more so when other jobs share the cores
progress: true       # SB3's progress bar (tqdm + rich)
checkpoint_every: 5000   # steps between saves of model.zip (and a final one)
reward_scale: 100.0  # the agent sees reward × this (summary.json, TensorBoard and Monitor keep the env's own):
                     # a step moves the hand by at most 5 mm, so the env's rewards are ~1e-3 per step and
                     # SAC's entropy bonus (α starts at 1) swamps them; 100 brings them to SB3's usual scale
qlog_every: 5000     # steps per qlog/steps_XXXXXXXX.npz (float32 joint configurations of every step)
safety: null         # the action layer over the env's scene (stess_torch/envs/methods.py): null = the env's own
                     # (stess for the safe envs, none for *Unsafe); stess, none, penalty, lagrangian, qp_filter, atacom
penalty: {weight: 0.05}   # safety=penalty: reward − weight·cost (env reward units: a success is +1; not tuned)
atacom: {gain: 5.0}       # safety=atacom: K_c (1/s) of the error correction, as the hierarchy's task gains
lagrangian:               # safety=lagrangian: λ ≥ 0 for cost_limit (cost steps per episode), PID form
  cost_limit: 2.0         # 1 % of a 200-step episode in the margin
  lr: 0.002               # K_i (plain PPO-Lagrangian's learning rate of λ); kp, kd: Stooke et al.'s P and D
  kp: 0.0
  kd: 0.0
  init: 0.0
eval:
  episodes: 1        # deterministic evaluation episodes at the end (fixed target: one is exact)
  heldout: 50        # *Random envs: held-out targets, drawn once with heldout_seed as exp.heldout is
  heldout_seed: 12345
sac:                 # SB3 defaults except where a comment says why
  learning_starts: 1000   # one random exploration phase of 5 roll-outs before updates
  buffer_size: 1000000
  batch_size: 128    # SB3: 256 with [256, 256]; an update then takes more than twice as long
                     # as at 128/[128, 128] (docs/results/rl.md, "Wall time")
  gamma: 0.99
  learning_rate: 0.0003
  train_freq: 1
  gradient_steps: 1
  policy_kwargs: {net_arch: [128, 128]}
ppo:
  n_steps: 512       # 2.5 roll-outs per update: a 5k-step budget still gets 10 updates
  batch_size: 64
  n_epochs: 10
  gamma: 0.99
  learning_rate: 0.0003
  ent_coef: 0.0
  policy_kwargs: {net_arch: [64, 64]}

hydra:
  run:
    dir: outputs/rl/${env}/${algo}_seed${seed}_${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
