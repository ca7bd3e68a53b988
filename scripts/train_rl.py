"""Deep RL in the safe space: python scripts/train_rl.py algo=sac env=ReachAvoid seed=0 timesteps=20000

The same as the installed ``stess-train-rl`` command; see stess_torch/cli/train_rl.py.
"""

import sys
from pathlib import Path

# From a checkout without an install, the package lies next to this folder.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stess_torch.cli.train_rl import main  # noqa: E402

if __name__ == "__main__":
    main()
