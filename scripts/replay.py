"""Replay a trial's learned policy in PyBullet: ``python scripts/replay.py RUN_DIR/trial_XX``.

A thin wrapper of :mod:`stess_torch.cli.replay` (installed as ``stess-replay``).
"""

from stess_torch.cli.replay import main

if __name__ == "__main__":
    main()
