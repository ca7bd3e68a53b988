# PyBullet, DIRECT by default (sim.gui=true for a window); joints under velocity control.
name: bullet
dt: 0.01
gui: false
substeps: 1
max_force: 1000
solver_iterations: 1000   # PyBullet stops at its residual (1e-12) long before; 50 lets a changing command lag
self_collision: false     # true: PyBullet self-collision on (parent excluded); roll-outs count arm-arm contacts (summary.json)
