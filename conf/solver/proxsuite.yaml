# The QP cascade backend (stess_torch.hierarchy.CascadeSolver).
backend: proxsuite
damping: 1.0e-4   # λ of eq. 5: regularizes q̇ near singularities
# +solver.compiled=true: the level loop in C++ (backends/_cascade.cpp, built by pip install;
# ~8x faster at B = 1; answers equal to ~1e-12, not bit for bit the Python loop's). Off by
# default, and not a key here: a grasp run's solver.backend=daqp inherits this group's keys,
# which DAQP refuses, and recorded runs' configs stay as they were.
