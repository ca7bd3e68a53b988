"""Run a whole experiment: python scripts/train.py exp=reach3d_avoid [trials=10] [seed=0] [sim=kinematic] ...

The same as the installed ``stess-train`` command; see stess_torch/cli/train.py.
"""

import sys
from pathlib import Path

# From a checkout without an install, the package lies next to this folder.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from stess_torch.cli.train import main  # noqa: E402

if __name__ == "__main__":
    main()
