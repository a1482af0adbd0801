"""Plant models: ``f(t, x, u)`` for simulation and the model terms the laws need."""
