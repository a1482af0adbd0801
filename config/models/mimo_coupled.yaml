# A 2×2 MIMO model with vector relative degree (2, 1) whose internal coordinate is not a state nor a
# sum of two: eta = x4 − x1 x2 + x1 sin(x3) (L_g eta = 0 for both inputs). The candidate search
# cannot find it; the straightening-out of the (involutive) input distribution does, by the method of
# characteristics. G = I (det G = 1); on z = 0 the internal state obeys eta' = −eta: minimum phase.
# x1, x2: pendulum angle [rad] and rate [rad/s]; x3: a first-order lag [rad] driven by u2; x4: a
# coupled filter state.
name: mimo_coupled
description: MIMO, vector relative degree (2, 1), eta found by the method of characteristics
states: [x1, x2, x3, x4]
inputs: [u1, u2]
f: [x2, "-sin(x1)", "-x3", "-x4"]
g:
  u1: [0, 1, 0, x1]
  u2: [0, 0, 1, "-x1*cos(x3)"]
h: [x1, x3]
outputs: [angle, lag]
