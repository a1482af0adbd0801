# Lecture Example 3 (section 3.2): a Van der Pol-like oscillator, y = x1, relative degree 2.
# Law (errata 4): u = -2 w (1 - mu x1^2) x2 + w^2 x1 + v.
name: example3
description: Van der Pol-like oscillator (lecture Example 3)
states: [x1, x2]
inputs: [u]
parameters:
  w: 1.0    # [rad/s] natural frequency
  mu: 0.5   # [1/m^2] nonlinear damping coefficient
f: [x2, "2*w*(1 - mu*x1**2)*x2 - w**2*x1"]
g: [0, 1]
h: [x1]
outputs: [y]
equilibrium: [0, 0]
