# Time-invariant PoWER (docs/protocol.md, "PoWER, time-invariant"); γ, K and initial roll-outs come from exp.
name: power
weighting: auto   # per_step for an RBF (kernel-wise credit), episodic for an MLP
