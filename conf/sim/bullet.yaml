# PyBullet, DIRECT by default (sim.gui=true for a window); joints under velocity control.
name: bullet
dt: 0.01
gui: false
substeps: 1
max_force: 1000
solver_iterations: 1000   # the default solver's cap on its way to the residual (1e-12): often hundreds are run; 50 lets a changing command lag
self_collision: false     # true: PyBullet self-collision on (parent excluded); roll-outs count arm-arm contacts (summary.json)
# +sim.constraint_solver=dantzig: Bullet's direct LCP solver in place of its default (si, sequential impulse): q̇ tracked
# to rounding, ~4x faster physics steps on the reaching runs; opt-in (not a key here): the grasps, held by friction,
# were tuned with si, and Dantzig changes every PyBullet result (docs/scale.md, "PyBullet's constraint solver")
