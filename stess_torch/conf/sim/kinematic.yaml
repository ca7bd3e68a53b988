# Batched torch integration q <- q + q̇·dt; collisions from the same scene primitives.
name: kinematic
dt: 0.01
