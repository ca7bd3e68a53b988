"""Test-session settings."""

import torch

# The suite runs many small tensor ops; on a shared 2-core machine extra intra-op
# threads only spin and wait (a control step got ~20x slower under load).
torch.set_num_threads(1)
