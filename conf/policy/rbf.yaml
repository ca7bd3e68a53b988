# Normalized RBF network (eq. 6); kernels come from exp.kernels, σ = d_max/√(2N).
name: rbf
sigma: null
learn_centers: false
learn_widths: false
