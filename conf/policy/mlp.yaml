# A small MLP with the RBF's interface (zero output at start): the paper's future work.
name: mlp
hidden: [64, 64]
activation: tanh
output_scale: 1.0
