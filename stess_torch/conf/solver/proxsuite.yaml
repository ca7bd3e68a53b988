# The QP cascade backend (stess_torch.hierarchy.CascadeSolver).
backend: proxsuite
damping: 1.0e-4   # λ of eq. 5: regularizes q̇ near singularities
