# The cross-entropy method (learners/cem.py): a whole generation of perturbed θ per
# iteration, μ and σ refitted to the elites. σ₀ = sqrt(exp.gamma) unless init_std is set.
name: cem
population: 10
n_elite: 3
std_floor: 0.01
init_std: null
