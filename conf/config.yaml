# stess_torch: compose an experiment from the groups below, e.g.
#   python scripts/train.py exp=reach2d_plane sim=kinematic policy=mlp trials=3
# exp comes last: an exp file may set keys of the others (reach2d_global: learner.lr, trials).
defaults:
  - robot: yumi_right
  - policy: rbf
  - learner: power
  - sim: bullet
  - solver: proxsuite
  - _self_
  - exp: reach3d_avoid
  - override hydra/launcher: joblib   # -m sweeps run locally in parallel processes

trials: 10          # independent learning trials (the paper: 10)
workers: auto       # processes the trials are split over (auto: one per core, at most one per trial);
                    # a trial computes the same in any of them (runs/parallel.py)
seed: 0             # trial i uses seed + i
device: cpu         # or cuda: kinematics, tasks and policies on the GPU, the cascade's QPs on the CPU
torch_threads: 1    # a control step is many small tensor ops: extra intra-op threads only spin (24x slower under load)
progress: true      # tqdm bar over roll-outs
checkpoint: true    # checkpoint.pt after every iteration of the lockstep loop
rollouts_per_iteration: 1  # learning roll-outs per trial and lockstep iteration (paper: 1); k > 1 gives
                           # bigger batches: k roll-outs drawn around the same θ, then told one by one
resume: null        # a run directory: continue that run from its checkpoint
view: false         # stream the newest roll-out of each trial to a browser (viser: pip install -e ".[viewer]")
view_port: 8080     # the live view's port on 127.0.0.1
view_keep: true     # view=true: after training the page says "finished" and the server stays up until Ctrl-C
robot:
  ee_link: null     # another end-effector link of the robot's URDF (null: the robot's own)
  # The fastest available path is the default: each fast path whose C++ extension is built (pip install
  # builds all three), else the torch path and one warning at start saying which extension is missing and
  # how to build it; naming a fast path explicitly where its extension is missing is an error.
  # The reference path: robot.kinematics=torch +solver.compiled=false (the fast one equals it to ~1e-12, not bit
  # for bit).
  kinematics: fastest  # FK: fastest (compiled where built, else torch), torch (pytorch-kinematics: the reference),
                    # compiled (our C++ chain, stess_torch/robot/kinematics/_chain.cpp, for batches of <= max_batch
                    # arms on the CPU in float64 without gradients: the batch's frames in one call, ~3 us for
                    # 10 arms; equal to 1e-16; an error if not built), auto (Pinocchio in place of our chain, if
                    # installed; equal to 1e-15), or pinocchio (always; an error where it cannot be had;
                    # pip install -e '.[fast]')
  max_batch: null   # the largest batch that runs on the compiled chain; null: every batch (compiled, fastest:
                    # our chain beats pytorch-kinematics at B = 1024 too), 8 (auto, pinocchio: Pinocchio's break-even)
  compiled_rows: auto   # the end-effector/point and clearance rows in C++ on CPU float64 frames without gradients
                        # (equal to 1e-12, not bit for bit; GPU, float32, gradients: the torch rows); auto: with
                        # robot.kinematics=fastest, where built; true/false: with any kinematics, always/never

hydra:
  run:
    dir: outputs/${exp.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.override_dirname}   # one run directory per job, e.g. exp=reach3d,seed=1
  job:
    chdir: false
    config:
      override_dirname:
        exclude_keys: [progress, resume, view, view_port, view_keep]
  # joblib's own default n_jobs=-1 is one job per core (each runs one torch thread); it is not
  # set here, since hydra.launcher.n_jobs would break any other launcher (submitit has no such key).
