# The QP cascade backend (stess_torch.hierarchy.CascadeSolver).
backend: proxsuite
damping: 1.0e-4   # λ of eq. 5: regularizes q̇ near singularities
# true: the level loop in C++ (backends/_cascade.cpp, built by pip install; ~8x faster at B = 1).
# Same answers to ~1e-12, not bit for bit the Python loop's, so recorded runs keep false.
compiled: false
