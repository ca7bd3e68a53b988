# PyBullet, DIRECT by default (sim.gui=true for a window); joints under velocity control.
name: bullet
dt: 0.01
gui: false
substeps: 1
max_force: 1000
