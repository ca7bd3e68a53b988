# The QP cascade backend (stess_torch.hierarchy.CascadeSolver).
backend: proxsuite
damping: 1.0e-4   # λ of eq. 5: regularizes q̇ near singularities
# solver.compiled (not a key here: a grasp run's solver.backend=daqp inherits this group's keys): the level
# loop in C++ (backends/_cascade.cpp, built by pip install; ~8x faster at B = 1; answers equal to ~1e-12,
# not bit for bit the Python loop's). Default auto: wherever it is built (else the Python loop, and one
# warning at start); +solver.compiled=false: the Python loop, the reference; +solver.compiled=true: an
# error where it is not built. DAQP has no compiled loop: auto and false are its own loop there.
