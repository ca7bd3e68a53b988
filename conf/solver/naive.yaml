# Rebuilds every QP from scratch each step through qpsolvers: the slow baseline.
backend: naive
damping: 1.0e-4
