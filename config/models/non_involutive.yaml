# Two inputs whose distribution span{g1, g2} is not involutive: [g1, g2] = (0, 0, 1) (Brockett's
# integrator with a stable third state). y = (x1, x2) has relative degree (1, 1) and G = I, so the
# law exists, but by Frobenius no eta with L_g eta = 0 completes z: the derivation reports it (the
# internal state's rate x3' = x1 u2 − x3 depends on the input).
name: non_involutive
description: MIMO with a non-involutive input distribution (no eta with L_g eta = 0 exists)
states: [x1, x2, x3]
inputs: [u1, u2]
f: [0, 0, "-x3"]
g:
  u1: [1, 0, 0]
  u2: [0, 1, x1]
h: [x1, x2]
outputs: [y1, y2]
