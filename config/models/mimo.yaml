# A two-input two-output example with vector relative degree (2, 1) and a decoupling matrix that is
# non-singular everywhere: G = [[1, 0], [x2, 2 + sin(x1)]], det G = 2 + sin(x1) >= 1.
# x1, x2: pendulum angle [rad] and rate [rad/s]; x3: a first-order lag driven by u2; x4: a filter of
# x3 that no input reaches (the internal state, zero dynamics eta' = -a eta: minimum phase).
name: mimo_pendulum_lag
description: MIMO example, vector relative degree (2, 1), G non-singular everywhere
states: [x1, x2, x3, x4]
inputs: [u1, u2]
parameters:
  a: 2.0    # [1/s] filter rate of x4
  c: 0.5    # [1/s] lag rate of x3
f: ["x2", "-sin(x1) + x3", "-c*x3", "-a*x4 + x3"]
g:
  u1: [0, 1, x2, 0]
  u2: [0, 0, "2 + sin(x1)", 0]
h: [x1, x3]
outputs: [angle, lag]
