"""Run a whole experiment: ``python scripts/train.py exp=reach3d_avoid [trials=10] [seed=0] [sim=kinematic] ...``.

A thin wrapper of :mod:`stess_torch.cli.train` (installed as ``stess-train``).
"""

from stess_torch.cli.train import main

if __name__ == "__main__":
    main()
