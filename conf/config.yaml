# stess_torch: compose an experiment from the groups below, e.g.
#   python scripts/train.py exp=reach2d_plane sim=kinematic policy=mlp trials=3
defaults:
  - exp: reach3d_avoid
  - robot: yumi_right
  - policy: rbf
  - learner: power
  - sim: bullet
  - solver: proxsuite
  - _self_

trials: 10          # independent learning trials (the paper: 10)
seed: 0             # trial i uses seed + i
device: cpu
torch_threads: 1    # a control step is many small tensor ops: extra intra-op threads only spin (24x slower under load)
progress: true      # tqdm bar over roll-outs

hydra:
  run:
    dir: outputs/${exp.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}
  job:
    chdir: false
