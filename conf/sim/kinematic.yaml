# Batched torch integration q <- q + q̇·dt; collisions from the same scene primitives.
name: kinematic
dt: 0.01
self_collision: false     # true: roll-outs count arm-arm contacts of sphere pairs (summary.json: self_contact_trials)
