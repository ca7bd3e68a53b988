# Normalized RBF network (eq. 6); kernels come from exp.kernels, σ = d_max/√(2N).
name: rbf
sigma: null
learn_centers: false
learn_widths: false
explore_centers: 0.01   # PoWER's γ for learned centers, in units of each kernel's σ² (learn_centers=true)
explore_widths: 0.01    # PoWER's γ for learned log σ (learn_widths=true)
