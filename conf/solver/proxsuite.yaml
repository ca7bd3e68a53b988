# The QP cascade backend (stess_torch.hierarchy.CascadeSolver).
backend: proxsuite
damping: 1.0e-4   # λ of eq. 5: regularizes q̇ near singularities
# +solver.compiled=true: the level loop in C++ (backends/_cascade.cpp, built by pip install;
# ~8x faster at B = 1; answers equal to ~1e-12, not bit for bit the Python loop's). Off by
# default, and not a key here: a grasp run's solver.backend=daqp inherits this group's keys,
# which DAQP refuses, and recorded runs' configs stay as they were.
# +solver.one_call=auto|true|false (default auto; not a key here, so recorded configs stay as they were): the whole
# control step of a roll-out (FK, every level's rows, the RBF policy, the cascade) as one C++ call
# (hierarchy/compiled_step.py). auto takes it where every task is one of the library's own kinds and
# +solver.compiled=true robot.kinematics=compiled robot.compiled_rows=true are all selected, else the
# step of separate pieces (equal to ~1e-12); true asks for it with the compiled cascade alone and is an
# error naming the piece it does not know; false never takes it.
