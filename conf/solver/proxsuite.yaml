# The QP cascade backend (stess_torch.hierarchy.CascadeSolver).
backend: proxsuite
damping: 1.0e-4   # λ of eq. 5: regularizes q̇ near singularities
# solver.compiled (not a key here: a grasp run's solver.backend=daqp inherits this group's keys): the level
# loop in C++ (backends/_cascade.cpp, built by pip install; ~8x faster at B = 1; answers equal to ~1e-12,
# not bit for bit the Python loop's). Default auto: wherever it is built (else the Python loop, and one
# warning at start); +solver.compiled=false: the Python loop, the reference; +solver.compiled=true: an
# error where it is not built. DAQP has no compiled loop: auto and false are its own loop there.
# +solver.one_call=auto|true|false (default auto; not a key here, so recorded configs stay as they were): the whole
# control step of a roll-out (FK, every level's rows, the RBF policy, the cascade) as one C++ call
# (hierarchy/compiled_step.py). auto takes it where every task is one of the library's own kinds and the
# compiled cascade, chain and rows are all in use (the defaults, where built), else the step of separate
# pieces (equal to ~1e-12); true asks for it with the compiled cascade alone and is an error naming the
# piece it does not know; false never takes it.
