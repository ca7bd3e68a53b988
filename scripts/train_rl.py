"""Deep RL in the safe space: ``python scripts/train_rl.py algo=sac env=ReachAvoid seed=0 timesteps=20000``.

A thin wrapper of :mod:`stess_torch.cli.train_rl` (installed as ``stess-train-rl``; needs the ``rl`` extra).
"""

from stess_torch.cli.train_rl import main

if __name__ == "__main__":
    main()
